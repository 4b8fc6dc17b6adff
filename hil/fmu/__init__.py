"""hil/fmu.

fmpy is imported here first: its `__init__` names libc with `ctypes.util.find_library("c")`,
which runs `ldconfig -p` in a subprocess (3-50 ms, on the plant worker's way to its first
step); on glibc the name is `libc.so.6`, and this process has it loaded already, so fmpy is
told that while it loads.
"""

from __future__ import annotations

import os
import sys


def _import_fmpy() -> None:
    if "fmpy" in sys.modules or not sys.platform.startswith("linux"):
        return
    try:
        glibc = bool(os.confstr("CS_GNU_LIBC_VERSION"))
    except (ValueError, OSError):
        glibc = False
    if not glibc:  # musl and others: fmpy's own lookup
        return
    import ctypes.util

    find = ctypes.util.find_library

    def libc_known(name: str) -> str | None:
        return "libc.so.6" if name == "c" else find(name)

    ctypes.util.find_library = libc_known
    try:
        import fmpy  # noqa: F401
    finally:
        ctypes.util.find_library = find


_import_fmpy()
