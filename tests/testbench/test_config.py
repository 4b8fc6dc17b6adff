"""Scenario validation: every problem at once, each naming file, key, value and expectation."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hil.errors import ConfigError
from testbench.scenario.schema import load_scenario

ROOT = Path(__file__).parents[2]
CASE1 = ROOT / "scenarios" / "hovercraft_case1.toml"


def scenario_text(**replace: str) -> str:
    text = CASE1.read_text().replace('"../fmus', f'"{ROOT}/fmus')
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


def problems(tmp_path: Path, text: str) -> str:
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_scenario(p)
    return str(exc.value)


def test_shipped_scenarios_load():
    for path in (ROOT / "scenarios").glob("hovercraft_case*.toml"):
        s = load_scenario(path)
        assert s.controller.period == pytest.approx(0.1) and s.samples == 600


def test_all_problems_reported_at_once(tmp_path):
    text = problems(tmp_path, scenario_text(**{
        'clock = "lockstep"': 'clock = "fast"', "duration = 60.0": 'duration = "long"',
        "seed = 1": "seed = -3", "period = 0.1": "period = 0.0123",
        "max_rmse_pos_m": "max_rmse_position",
    }))
    f = str(tmp_path / "s.toml")
    assert f"{f}: clock = 'fast': expected one of ['lockstep', 'realtime']" in text
    assert "duration = 'long': expected a positive number" in text
    assert "seed = -3: expected a non-negative integer" in text
    assert "controller.period = 0.0123: expected a whole multiple of plant.step" in text
    assert "criteria.max_rmse_position = 1.25: expected one of the keys" in text


def test_missing_table_and_unknown_top_key(tmp_path):
    text = scenario_text().split("[controller]")[0] + "\n[faults]\nx = 1\n"
    out = problems(tmp_path, text)
    assert "controller = missing: expected a table" in out
    assert "faults = {'x': 1}: expected one of the top-level keys" in out


def test_bad_command_address_and_binding(tmp_path):
    out = problems(tmp_path, scenario_text(**{
        'address = "udp:127.0.0.1:0"': 'address = "tcp:localhost"',
        'command = [': 'command = "python" #[',
        '"../fmus/hovercraft/binding.toml"'.replace("../", f"{ROOT}/"): '"missing.toml"',
    }))
    assert "link.address = 'tcp:localhost': expected 'udp:HOST:PORT'" in out
    assert "controller.command = 'python': expected a non-empty list of strings" in out
    assert "plant.binding = 'missing.toml': expected an existing binding file" in out


def test_parameter_types(tmp_path):
    out = problems(tmp_path, scenario_text(**{"wind_on = 1": 'wind_on = "yes"'}))
    assert "plant.parameters.wind_on = 'yes': expected a finite number" in out


def run_cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "testbench.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


def test_cli_config_error_exits_2_without_traceback(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(scenario_text(**{'clock = "lockstep"': 'clock = "fast"'}))
    res = run_cli("run", str(p), "--out", str(tmp_path / "out"))
    assert res.returncode == 2
    assert "clock = 'fast'" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()


def test_cli_unknown_parameter_names_closest(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(scenario_text(**{"wind_on = 1": "wind_onn = 1"}))
    res = run_cli("run", str(p), "--out", str(tmp_path / "out"))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "plant.parameters.wind_onn = 1.0: expected a parameter of the binding or the FMU " \
           "(closest: wind_on" in res.stderr
    assert not (tmp_path / "out").exists()


def test_cli_usage_error_exits_2():
    res = run_cli("run")
    assert res.returncode == 2 and "usage" in res.stderr
