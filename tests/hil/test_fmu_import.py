"""hil.fmu imports fmpy without fmpy's libc lookup (an `ldconfig -p` subprocess)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROBE = """
import ctypes.util
asked = []
real = ctypes.util.find_library
def noting(name):
    asked.append(name)
    return real(name)
ctypes.util.find_library = noting
import hil.fmu
import fmpy
assert ctypes.util.find_library is noting  # put back
fmpy.calloc(1, 8)  # fmpy's libc works
print(asked)
"""


def test_fmpy_is_imported_without_looking_libc_up():
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True,
                          cwd=ROOT, check=True)
    assert done.stdout.strip() == "[]"
