"""Reading a user's files: bounded, regular files only, a clear problem for each thing wrong.

Every file a config names (scenario, binding, campaign and its bases, delay traces, DBC) is
read through `read_bounded`, so a device (`/dev/zero`), a FIFO or a huge file is one
`ConfigError` instead of a hang or gigabytes of memory; `path_problem` says what is wrong
with a path string itself (empty, an embedded NUL, too long) before the OS is asked.
"""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path

from hil.errors import ConfigError, Problem

MAX_FILE_BYTES = 16 * 1024 * 1024  # a config, trace or DBC file larger than this is refused
MAX_PATH_CHARS = 4096  # Linux PATH_MAX
MAX_NAME_CHARS = 255  # one path component (NAME_MAX)


def path_problem(value: object) -> str | None:
    """What is wrong with `value` as a path (None: nothing, the OS may be asked about it)."""
    if isinstance(value, Path):
        value = str(value)
    if not isinstance(value, str) or not value:
        return "a non-empty path"
    if "\0" in value:
        return "a path without NUL characters"
    if len(value) > MAX_PATH_CHARS:
        return f"a path of at most {MAX_PATH_CHARS} characters (this one has {len(value)})"
    if any(len(part) > MAX_NAME_CHARS for part in value.split("/")):
        return f"a path whose file and folder names have at most {MAX_NAME_CHARS} characters"
    return None


def read_bounded(path: Path, what: str, limit: int = MAX_FILE_BYTES,
                 encoding: str = "utf-8") -> str:
    """The text of a regular file of at most `limit` bytes; anything else (missing,
    a folder, a device or FIFO, too large, not text) is a ConfigError naming the file."""
    file = str(path)[:200]

    def fail(key: str, value: object, expected: str) -> ConfigError:
        return ConfigError([Problem(file, key, value, expected)])

    bad = path_problem(str(path))
    if bad is not None:
        raise fail("(file)", None, f"an existing {what}: {bad}")
    try:
        # O_NONBLOCK: opening a FIFO without a writer must not block; cleared for reading.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise fail("(file)", None, f"an existing {what}") from None
    except OSError as exc:
        raise fail("(file)", None, f"an existing, readable {what} ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise fail("(file)", None, f"an existing {what} (a regular file, not a folder or "
                       "a device)")
        if st.st_size > limit:
            raise fail("(file)", f"{st.st_size} bytes", f"a {what} of at most {limit} bytes")
        os.set_blocking(fd, True)
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise fail("(file)", None, f"a readable {what} ({exc.strerror})") from None
    finally:
        os.close(fd)
    if len(data) > limit:
        raise fail("(file)", "more bytes", f"a {what} of at most {limit} bytes")
    try:
        return data.decode(encoding)
    except UnicodeDecodeError as exc:
        raise fail("(encoding)", str(exc)[:120], f"a {what} in {encoding}") from None


def read_toml(path: Path, what: str) -> tuple[str, dict]:
    """(text, document) of the file; `what` names the kind of file in the message."""
    text = read_bounded(path, what)
    try:
        return text, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([Problem(str(path), "(syntax)", str(exc), "valid TOML")]) from None
    except RecursionError:
        raise ConfigError([Problem(str(path), "(syntax)", "nested too deeply",
                                   "valid TOML")]) from None
