"""Reading a user's TOML file: a missing file or bad syntax is a ConfigError naming it."""

from __future__ import annotations

import tomllib
from pathlib import Path

from hil.errors import ConfigError, Problem


def read_toml(path: Path, what: str) -> tuple[str, dict]:
    """(text, document) of the file; `what` names the kind of file in the message."""
    try:
        text = path.read_text()
    except (FileNotFoundError, IsADirectoryError):
        raise ConfigError([Problem(str(path), "(file)", None, f"an existing {what}")]) from None
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([Problem(str(path), "(syntax)", str(exc), "valid TOML")]) from None
