"""Second-toolchain FMUs as plants in a closed loop with the real hovercraft NMPC process,
configured only by a binding and a scenario (no code)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario
from tests.byo.conftest import boat_binding, need

SCENARIO = """\
name = "{name}"
duration = 8.0
clock = "lockstep"
seed = 1

[plant]
binding = "{binding}"
step = 0.01
parameters = {{ {parameters} }}

[controller]
command = ["{{python}}", "-m", "controllers.hovercraft_nmpc", "--reference", "{{reference}}"]
period = 0.1

[reference]
name = "case1"

[criteria]
max_rmse_pos_m = 1.0
max_deadline_miss_ratio = 0.05
"""


def scenario(tmp_path: Path, name: str, binding: Path, parameters: str = "") -> Path:
    path = tmp_path / f"scenario-{name}.toml"
    path.write_text(SCENARIO.format(name=name, binding=binding, parameters=parameters))
    return path


def _run(tmp_path: Path, path: Path) -> dict:
    outcome = run_scenario(load_scenario(path), tmp_path / "out", say=lambda *_: None)
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result == json.loads(json.dumps(outcome.result))
    assert (tmp_path / "out" / "log.mcap").stat().st_size > 0
    return result


def test_casadi_fmi3_me_boat_under_nmpc(tmp_path, byo_fmus) -> None:
    """CasADi DaeBuilder export (FMI 3.0 model exchange), integrated by CVode in hil."""
    binding = boat_binding(tmp_path / "boat.toml", byo_fmus["boat3"], 'method = "cvode"')
    result = _run(tmp_path, scenario(tmp_path, "casadi-boat", binding, "mass = 2.6"))
    assert result["verdict"] == "pass", result["reasons"]
    assert result["samples"] == 80
    assert result["metrics"]["tracking"]["rmse_pos_m"] < 1.0


def test_pythonfmu_fmi2_cs_boat_under_nmpc(tmp_path, byo_fmus) -> None:
    """PythonFMU export (FMI 2.0 co-simulation, its own RK4 inside doStep)."""
    fmu = need(byo_fmus, "boat2")
    binding = boat_binding(tmp_path / "boat.toml", fmu, fmi_version=2)
    result = _run(tmp_path, scenario(tmp_path, "pythonfmu-boat", binding, "m = 2.4"))
    assert result["verdict"] == "pass", result["reasons"]


@pytest.mark.parametrize("method", ["rk4"])
def test_fixed_step_solver_from_the_binding(tmp_path, byo_fmus, method) -> None:
    binding = boat_binding(tmp_path / "boat.toml", byo_fmus["boat3"],
                           f'method = "{method}"\nstep = 0.005')
    result = _run(tmp_path, scenario(tmp_path, "casadi-boat-rk4", binding))
    assert result["verdict"] == "pass", result["reasons"]
