"""Per-topic content digests of six lockstep runs, wall-clock and CPU fields left out.

Why: performance work must not change what a lockstep run computes (issue 15: the same log
content for the same seed). Run it on the tree before a change and on the tree after, and
``diff`` the two outputs: no line may differ. The runs are Case 1, the loss scenario, the ROV
over CAN, and 10-20 s of the tricopter, the helicopter and the field robot.

    python -m benchmarks.log_digest OUT_DIR > before.txt   # OUT_DIR: a new folder

A field is left out when it measures the machine rather than the run: any key naming wall
time or CPU, a controller's timing telemetry (solve_ms and kin), the controller's pid and
command line in the start event, and a CAN telemetry frame's SolveTime.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

from testbench.log.reader import read_log

ROOT = Path(__file__).resolve().parent.parent
RUNS = (("case1", "scenarios/hovercraft_case1.toml", ()),
        ("loss", "scenarios/faults/hovercraft_loss.toml", ()),
        ("rov", "scenarios/rov/rov_docking_nmpc.toml", ()),
        ("tricopter", "scenarios/tricopter/payload_drop_nmhe.toml", ("--duration", "10")),
        ("heli", "scenarios/helicopter/square_wind_dobc.toml", ("--duration", "10")),
        ("field", "scenarios/field_robot/field_path_nmhe.toml", ("--duration", "20")))
TIMING = {"solve_ms", "step_ms", "check_us", "solve_cpu", "solve_cpu_ms", "mhe_ms", "mpc_ms",
          "nmpc_ms", "nmhe_ms", "cpu_ms", "eval_us", "solve_us"}


def _clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items() if "wall" not in k and "cpu" not in k}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x


def scrub(topic: str, d: dict) -> Any:
    """The message without what measures the machine."""
    if topic == "/events" and d.get("kind") == "controller_started":
        d = {k: v for k, v in d.items() if k not in ("message", "details")}
    if topic.endswith("/telemetry") and d.get("name") in TIMING:
        d = {k: v for k, v in d.items() if k != "value"}
    f = d.get("fields")
    if isinstance(f, dict) and ("SolveTime" in f or f.get("name") in TIMING):
        d = {**d, "fields": {k: v for k, v in f.items() if k not in ("SolveTime", "value")}}
        d.pop("raw", None)
    return _clean(d)


def digest(log: Path) -> dict[str, tuple[int, str]]:
    """topic -> (messages, sha256 prefix of their scrubbed JSON in order)."""
    hashes: dict[str, Any] = {}
    counts: dict[str, int] = {}
    for m in read_log(log):
        h = hashes.setdefault(m.topic, hashlib.sha256())
        h.update(json.dumps(scrub(m.topic, m.data), sort_keys=True).encode())
        counts[m.topic] = counts.get(m.topic, 0) + 1
    return {t: (counts[t], hashes[t].hexdigest()[:16]) for t in sorted(hashes)}


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m benchmarks.log_digest OUT_DIR", file=sys.stderr)
        return 2
    out = Path(args[0])
    if out.exists():
        print(f"log_digest: {out} exists: give a new folder", file=sys.stderr)
        return 2
    for name, scenario, extra in RUNS:
        run = out / name
        subprocess.run([sys.executable, "-m", "testbench.cli", "run", scenario, "--out",
                        str(run), *extra], cwd=ROOT, capture_output=True, check=False)
        if not (run / "log.mcap").exists():
            print(f"{name}: NO LOG")
            continue
        verdict = json.loads((run / "result.json").read_text()).get("verdict")
        print(f"{name}: verdict={verdict}")
        for topic, (n, h) in digest(run / "log.mcap").items():
            print(f"  {name} {topic} n={n} {h}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
