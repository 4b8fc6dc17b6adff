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

from tests.byo.conftest import pythonfmu_build

ROOT = Path(__file__).parents[2]

TANK = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Tank(Fmi2Slave):
    description = "A heated tank: level h, temperature, a lag x1; no vehicle names"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.h, self.temperature, self.x1 = 0.2, 20.0, 0.0
        self.heater = self.q_in = 0.0
        for name in ("h", "temperature", "x1"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        for name in ("heater", "q_in"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))

    def do_step(self, current_time, step_size):
        n = max(1, round(step_size / 0.001))
        dt = step_size / n
        for _ in range(n):
            q = min(max(self.q_in, 0.0), 2.0)
            p = min(max(self.heater, 0.0), 500.0)
            self.h += dt * (q - 0.5 * self.h)
            self.temperature += dt * (p - 2.0 * (self.temperature - 20.0)) / 10.0
            self.x1 += dt * (-self.x1 + self.h)
        return True
'''

SIGNALS = """
[signals.state]
h = { var = "h", unit = "m" }
temperature = { var = "temperature" }
x1 = { var = "x1" }
[signals.actuators]
heater = { var = "heater", scale = 500.0, limits = [0.0, 500.0] }
q_in = { var = "q_in", limits = [0.0, 2.0] }
"""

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


@pytest.fixture(scope="module")
def tank(tmp_path_factory) -> Path:
    pytest.importorskip("pythonfmu")
    return pythonfmu_build(TANK, "Tank", tmp_path_factory.mktemp("tank"))


def _setup(tmp_path: Path, tank: Path, kind: str, clock: str = "lockstep") -> Path:
    (tmp_path / "binding.toml").write_text(f'fmu = "{tank}"\n{SIGNALS}{MAPS[kind]}')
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
