"""The digest the before/after comparison of lockstep logs rests on: the same seed gives the
same digest, another seed does not, and the scrub leaves out only what measures the machine."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from benchmarks.log_digest import ROOT, digest, scrub


def _run(out: Path, *extra: str) -> Path:
    """3 s of the loss scenario: its dropped frames are seeded draws."""
    subprocess.run([sys.executable, "-m", "testbench.cli", "run",
                    "scenarios/faults/hovercraft_loss.toml", "--out", str(out), "--duration",
                    "3", *extra], cwd=ROOT, check=False, capture_output=True)
    return out / "log.mcap"


def test_same_seed_same_digest_and_another_seed_differs(tmp_path: Path) -> None:
    a, b = digest(_run(tmp_path / "a")), digest(_run(tmp_path / "b"))
    assert a == b and "/plant/state" in a and "/link/mav0/to_plant" in a
    c = digest(_run(tmp_path / "c", "--set", "seed=12345"))
    link = "/link/mav0/to_controller"
    assert c[link] != a[link] and c[link][0] == a[link][0]  # same frames, other fates


def test_scrub_drops_machine_fields_only() -> None:
    msg = {"t": 1.0, "wall_s": 3.2, "signals": {"x": 1.0, "step_cpu_ms": 2.0}}
    assert scrub("/plant/state", msg) == {"t": 1.0, "signals": {"x": 1.0}}
    tel = {"t": 1.0, "name": "solve_ms", "value": 0.4}
    assert scrub("/controller/telemetry", tel) == {"t": 1.0, "name": "solve_ms"}
    kept = {"t": 1.0, "name": "iters", "value": 3.0}
    assert scrub("/controller/telemetry", kept) == kept
    frame = {"raw": "AAE=", "fields": {"SolveTime": 1.7, "Counter": 2.0}}
    assert scrub("/link/can0/to_plant", frame) == {"fields": {"Counter": 2.0}}
