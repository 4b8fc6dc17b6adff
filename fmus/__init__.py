"""Built-in plant FMUs, built from C sources by :mod:`fmus.build`."""

from __future__ import annotations

from typing import Any

__all__ = ["FmuBuildError", "builtin_plants", "ensure_fmu", "plant_dir"]


def __getattr__(name: str) -> Any:
    # Lazy, so that ``python -m fmus.build`` does not import fmus.build twice.
    if name in __all__:
        from fmus import build

        return getattr(build, name)
    raise AttributeError(f"module 'fmus' has no attribute {name!r}")
