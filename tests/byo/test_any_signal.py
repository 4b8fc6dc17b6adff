"""Any signal crosses the MAVLink link by name: a PythonFMU plant whose signals have no
vehicle names (`h`, `temperature`, `x1`; inputs `heater`, `q_in`) in closed loop with a small
controller process (`tests.byo.signal_controller`) through `hilbench run`, once with every
signal in the generic carrier and once with standard messages carrying what they can."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.byo.conftest import tank_binding

ROOT = Path(__file__).parents[2]

MAPS = {
    "carrier": "",
    "standard": """
[mavlink]
state = ["HIL_SENSOR"]
command = "SET_ATTITUDE_TARGET"
carrier = "NAMED_VALUE_FLOAT"
[mavlink.fields.SET_ATTITUDE_TARGET]
thrust = "heater"
""",
}

CARRIED_BY = {
    "carrier": {"state.h": "DEBUG_FLOAT_ARRAY 'state' array_id 0 data[0]",
                "state.temperature": "DEBUG_FLOAT_ARRAY 'state' array_id 0 data[1]",
                "actuators.q_in": "DEBUG_FLOAT_ARRAY 'actuators' array_id 256 data[1]"},
    "standard": {"state.temperature": "HIL_SENSOR.temperature",
                 "actuators.heater": "SET_ATTITUDE_TARGET.thrust",
                 "state.x1": "NAMED_VALUE_FLOAT 'x1'"},
}

SCENARIO = """
name = "tank-{kind}"
duration = 12.0
clock = "{clock}"
seed = 1
[plant]
binding = "binding.toml"
step = 0.01
[controller]
command = ["{{python}}", "-m", "tests.byo.signal_controller"]
period = 0.1
"""


def _setup(tmp_path: Path, tank: Path, kind: str, clock: str = "lockstep") -> Path:
    tank_binding(tmp_path / "binding.toml", tank, MAPS[kind])
    path = tmp_path / "scenario.toml"
    path.write_text(SCENARIO.format(kind=kind, clock=clock))
    return path


def _final_state(log: Path) -> dict:
    from testbench.log.reader import read_log

    last = None
    for m in read_log(log):
        if m.topic == "/plant/state":
            last = m.data
    assert last is not None
    return last["signals"]


@pytest.mark.parametrize("kind", list(MAPS))
def test_non_vehicle_plant_closed_loop(tmp_path, tank, kind) -> None:
    scenario = _setup(tmp_path, tank, kind)
    inspect = subprocess.run([sys.executable, "-m", "testbench.cli", "inspect",
                              str(tmp_path / "binding.toml")], capture_output=True, text=True,
                             cwd=ROOT, timeout=120)
    assert inspect.returncode == 0, inspect.stderr
    for where in CARRIED_BY[kind].values():
        assert where in inspect.stdout, inspect.stdout
    done = subprocess.run([sys.executable, "-m", "testbench.cli", "run", str(scenario),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["verdict"] == "pass" and result["samples"] == 120
    assert result["commands"] == 120  # one command per sample, in lockstep
    carried = result["transport"]["messages"]["carried_by"]
    assert CARRIED_BY[kind].items() <= carried.items()
    final = _final_state(tmp_path / "out" / "log.mcap")
    # the controller saw h and temperature by name and drove them to its set-points
    assert abs(final["temperature"] - 40.0) < 0.5 and abs(final["h"] - 1.0) < 0.05
    audit = subprocess.run([sys.executable, "-m", "testbench.cli", "audit",
                            str(tmp_path / "out" / "log.mcap"), "--json",
                            str(tmp_path / "audit.json")], capture_output=True, text=True,
                           cwd=ROOT, timeout=120)
    assert audit.returncode == 0, audit.stderr
    link = json.loads((tmp_path / "audit.json").read_text())["link"]
    # the detector found the sample in the binding's marker (HIL_SENSOR, or ODOMETRY)
    assert link["/link/mav0/to_controller"]["sample_age_ms"]["n"] == 120


def test_non_vehicle_plant_realtime(tmp_path, tank) -> None:
    scenario = _setup(tmp_path, tank, "carrier", clock="realtime")
    done = subprocess.run([sys.executable, "-m", "testbench.cli", "run", str(scenario),
                           "--out", str(tmp_path / "out")], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["verdict"] == "pass", (done.stdout, result["reasons"])
    final = _final_state(tmp_path / "out" / "log.mcap")
    assert abs(final["temperature"] - 40.0) < 1.0
