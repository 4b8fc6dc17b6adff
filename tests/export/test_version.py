"""`hilbench --version` prints the installed version and exits 0 (it used to exit 2)."""

from __future__ import annotations

import os
import subprocess
from importlib import metadata
from pathlib import Path

HILBENCH = str(Path(os.sys.executable).parent / "hilbench")


def test_version_prints_and_exits_0() -> None:
    p = subprocess.run([HILBENCH, "--version"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == f"hilbench {metadata.version('hilbench')}"
