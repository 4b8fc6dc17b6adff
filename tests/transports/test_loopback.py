"""A new transport is one folder plus one registry line: the test-only loopback transport
(`tests/transports/loopback/`) runs a hovercraft lockstep case with the real NMPC in its own
process, and nothing outside its folder names it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hil import transports
from testbench.log.reader import read_log
from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario
from tests.transports import loopback

ROOT = Path(__file__).parents[2]

BINDING = """
fmu = "hovercraft"
transport = "loopback"
[signals.state]
x = { var = "x", unit = "m" }
y = { var = "y", unit = "m" }
psi = { var = "psi", unit = "rad" }
u = { var = "u", unit = "m/s" }
v = { var = "v", unit = "m/s" }
r = { var = "r", unit = "rad/s" }
[signals.actuators]
tau_u = { var = "tau_u", unit = "N", limits = [-1.5, 1.5] }
tau_r = { var = "tau_r", unit = "N.m", limits = [-2.0, 2.0] }
"""

SCENARIO = """
name = "loopback-case1"
duration = 4.0
clock = "lockstep"
seed = 3
[plant]
binding = "binding.toml"
step = 0.005
[controller]
command = ["{python}", "-m", "tests.transports.loopback.controller"]
period = 0.1
[reference]
name = "case1"
[link]
address = "ADDRESS"
[link.impair.to_controller]
loss = 0.1
"""


@pytest.fixture
def registered():
    loopback.register()
    yield
    transports.REGISTRY.pop(loopback.NAME)


def _scenario(tmp_path: Path, address: str = "auto") -> Path:
    (tmp_path / "binding.toml").write_text(BINDING)
    path = tmp_path / "scenario.toml"
    path.write_text(SCENARIO.replace("ADDRESS", address))
    return path


def test_hovercraft_lockstep_over_the_loopback_transport(registered, tmp_path):
    scenario = load_scenario(_scenario(tmp_path))
    assert scenario.link.transport == "loopback"
    r = run_scenario(scenario, tmp_path / "run", say=lambda *_: None).result
    assert r["verdict"] == "pass", r["reasons"]
    assert r["samples"] == 40  # one per 0.1 s over 4 s
    dropped = r["metrics"]["timing"]["frames"]["to_controller"].get("dropped", 0)
    assert 0 < dropped < 40 and r["commands"] < 40  # a dropped sample is never answered
    assert r["commands"] + dropped >= 40
    assert r["metrics"]["tracking"]["rmse_pos_m"] < 2.0
    topics = {m.topic for m in read_log(tmp_path / "run" / "log.mcap")}
    assert {"/link/lo0/to_controller", "/link/lo0/to_plant", "/plant/state"} <= topics


def test_an_address_of_another_transport_is_refused(registered, tmp_path):
    out = subprocess.run(
        [sys.executable, "-c", "import sys; from tests.transports import loopback; "
         "loopback.register(); from testbench.cli import main; sys.exit(main(sys.argv[1:]))",
         "run", str(_scenario(tmp_path, "udp:127.0.0.1:0")), "--out", str(tmp_path / "o")],
        capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "link.address = 'udp:127.0.0.1:0': expected 'loop:HOST:PORT'" in out.stderr


def test_nothing_outside_its_folder_names_it():
    names = ("loopback", "LoopbackTransport")
    for folder in ("hil", "testbench", "controllers", "fmus"):
        for f in (ROOT / folder).rglob("*.py"):
            assert not any(n in f.read_text() for n in names), f
