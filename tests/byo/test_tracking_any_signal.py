"""Generic tracking on a third-party plant: the PythonFMU tank of conftest.py, whose
signals (`h`, `temperature`, `x1`) no built-in metric knows, judged through `hilbench run`
by `[reference.signals]` (a CSV step, a Parquet series, a telemetry value) and per-signal
criteria; every number is recomputed here from the log alone."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.byo.conftest import tank_binding

ROOT = Path(__file__).parents[2]
BAND = 0.5  # K, the temperature's settling band

SCENARIO = f"""
name = "tank-tracking"
duration = 12.0
clock = "lockstep"
seed = 1
[plant]
binding = "binding.toml"
step = 0.01
[controller]
command = ["{{python}}", "-m", "tests.byo.signal_controller"]
period = 0.1
[reference.signals]
temperature = {{ file = "temperature.csv", column = "set", band = {BAND} }}
h = {{ file = "level.parquet", column = "h_ref", time = "time" }}
x1 = {{ telemetry = "x1_seen" }}
[criteria]
max_abs.x1 = 1e-3
max_rmse.temperature = 0.001
max_overshoot.temperature = 100.0
"""


def _states(log: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    from testbench.log.reader import read_log

    t, rows = [], []
    for m in read_log(log, ("/plant/state",)):
        t.append(m.data["t"])
        rows.append(m.data["signals"])
    return np.array(t), {k: np.array([r[k] for r in rows]) for k in rows[0]}


def test_third_party_signals_tracked_and_judged(tmp_path, tank) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    tank_binding(tmp_path / "binding.toml", tank)
    # a set-point step from 20 to 40 K at 3 s (the controller aims at 40 from the start)
    (tmp_path / "temperature.csv").write_text("t,set\n0,20\n3,20\n3.001,40\n12,40\n")
    pq.write_table(pa.table({"time": [0.0, 6.0, 12.0], "h_ref": [0.2, 1.0, 1.0]}),
                   tmp_path / "level.parquet")
    (tmp_path / "scenario.toml").write_text(SCENARIO)
    done = subprocess.run([sys.executable, "-m", "testbench.cli", "run",
                           str(tmp_path / "scenario.toml"), "--out", str(tmp_path / "out"),
                           "--json"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 1, done.stderr  # the tight RMSE bound fails, nothing else
    result = json.loads(done.stdout)
    assert result["verdict"] == "fail"
    assert len(result["reasons"]) == 1, result["reasons"]
    assert result["reasons"][0].startswith("max_rmse.temperature: tracking.rmse.temperature = ")
    tr = result["metrics"]["tracking"]
    assert "rmse_pos_m" not in tr and set(tr["mse"]) == {"temperature", "h", "x1"}

    t, s = _states(tmp_path / "out" / "log.mcap")
    ref_temp = np.interp(t, [0, 3, 3.001, 12], [20, 20, 40, 40])
    e_temp = s["temperature"] - ref_temp
    assert tr["rmse"]["temperature"] == pytest.approx(float(np.sqrt(np.mean(e_temp**2))),
                                                      rel=1e-9)
    e_h = s["h"] - np.interp(t, [0, 6, 12], [0.2, 1.0, 1.0])
    assert tr["max_abs"]["h"] == pytest.approx(float(np.max(np.abs(e_h))), rel=1e-9)
    # the telemetry value is the x1 the controller saw at each sample: float32 apart
    assert tr["samples"]["x1"] == 120 and tr["max_abs"]["x1"] < 1e-5
    # overshoot and settling after the step at 3 s, in its own direction (up)
    after = t > 3.001
    over = max(0.0, float(np.max(s["temperature"][after] - 40.0)))
    assert tr["overshoot"]["temperature"] == pytest.approx(over, abs=1e-9)
    outside = np.nonzero(np.abs(s["temperature"][after] - 40.0) > BAND)[0]
    settle = t[after][outside[-1]] - t[after][0] if outside.size else 0.0
    assert tr["settling_s"]["temperature"] == pytest.approx(settle, abs=1e-9)
    assert "h" not in tr["overshoot"]  # a ramp from rest, not held still before: no step
