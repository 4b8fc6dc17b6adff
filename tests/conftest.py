"""Plugins the whole suite may use (pytest allows this only in the top-level conftest)."""

pytest_plugins = ["pytester"]
