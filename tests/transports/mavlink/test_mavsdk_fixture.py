"""The `mavsdk_run` fixture's promise: a MAVSDK test that fails leaves no `hilbench run`
behind. A real pytest process runs a test that fails once MAVSDK is talking to the plant;
afterwards no process of that run is alive, and the run ended as an interrupted one."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.transports.mavlink.conftest import ROOT, free_port

pytest.importorskip("mavsdk", reason="MAVSDK-Python (the test extras) not installed")

INNER = '''
from tests.transports.mavlink.conftest import mavsdk_run, scenario  # noqa: F401 - fixtures


async def _fail(m, system):
    raise AssertionError("the test fails while MAVSDK talks to the plant")


def test_fails(mavsdk_run, scenario):
    path = scenario({{'clock = "lockstep"': 'clock = "realtime"',
                      'address = "udp:127.0.0.1:0"': 'address = "udp:127.0.0.1:{port}"'}})
    mavsdk_run([str(path), "--out", r"{out}"], {port}, "GROUND_STATION", _fail, 60.0)
'''


def _alive_with(text: str) -> list[int]:
    """Processes whose command line names ``text``."""
    pids = []
    for d in Path("/proc").iterdir():
        try:
            if d.name.isdigit() and text in (d / "cmdline").read_bytes().decode(errors="replace"):
                pids.append(int(d.name))
        except OSError:
            continue
    return [p for p in pids if p != os.getpid()]


def test_a_failing_mavsdk_test_leaves_no_run_behind(tmp_path: Path) -> None:
    out = tmp_path / "run"
    inner = tmp_path / "test_inner.py"
    inner.write_text(INNER.format(port=free_port(), out=out))
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        str(inner), "--basetemp", str(tmp_path / "base")], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 1, p.stdout + p.stderr  # the inner test failed
    assert "the test fails while MAVSDK talks to the plant" in p.stdout, p.stdout
    assert _alive_with(str(tmp_path)) == []  # hilbench (it names its scenario and --out)
    r = json.loads((out / "result.json").read_text())
    assert r["verdict"] == "aborted", r["verdict"]  # SIGTERM mid-run, not run to its end
