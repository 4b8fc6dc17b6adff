"""Test-only transports."""
