"""Binding files: each mistake a user can make gives a message naming file, key and value."""

from __future__ import annotations

from pathlib import Path

import pytest

from fmus.build import ensure_fmu
from hil.binding import load_binding
from hil.errors import ConfigError
from hil.fmu.plant import FmuPlant

BUILTIN = Path(__file__).parents[2] / "fmus" / "hovercraft" / "binding.toml"


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "binding.toml"
    p.write_text(text)
    return p


def problems(path: Path) -> str:
    with pytest.raises(ConfigError) as exc:
        load_binding(path)
    return str(exc.value)


def test_builtin_binding_loads():
    b = load_binding(BUILTIN)
    assert list(b.state) == ["x", "y", "psi", "u", "v", "r"]
    assert b.actuators["tau_u"].channel == 0
    assert b.actuators["tau_r"].to_physical(0.5) == pytest.approx(1.0)
    assert b.actuators["tau_r"].to_physical(3.0) == pytest.approx(2.0)  # clipped to limits
    assert b.actuators["tau_u"].to_normalised(-9.0) == -1.0


def test_scale_zero_and_inverted_limits_and_bad_channel(tmp_path):
    text = problems(write(tmp_path, '''
fmu = "hovercraft"
[signals.actuators]
tau_u = { var = "tau_u", channel = 0, scale = 0, limits = [2.0, -2.0] }
tau_r = { var = "tau_r", channel = 0 }
'''))
    assert "signals.actuators.tau_u.scale = 0: expected a non-zero number" in text
    assert "signals.actuators.tau_u.limits = [2.0, -2.0]: expected min <= max" in text
    assert "signals.actuators.tau_r.channel = 0: expected a channel not already used" in text
    assert str(tmp_path / "binding.toml") in text


def test_missing_fmu_and_var_and_unknown_key(tmp_path):
    text = problems(write(tmp_path, '''
[signals.state]
x = { unit = "m", colour = "red" }
[signals.sensors]
'''))
    assert "fmu = missing: expected a built-in plant name or a path to a .fmu" in text
    assert "signals.state.x.var = missing" in text
    assert "signals.state.x.colour = 'red': expected one of the keys" in text
    assert "signals.sensors = missing: expected one of ('state', 'actuators', 'parameters')" \
        in text


def test_wrong_type_and_syntax(tmp_path):
    text = problems(write(tmp_path, 'fmu = 3\nfmi_version = 4\n'))
    assert "fmu = 3: expected" in text and "fmi_version = 4: expected 2 or 3" in text
    assert "valid TOML" in problems(write(tmp_path, "fmu = [\n"))
    assert "an existing binding file" in problems(tmp_path / "nope.toml")


def test_binding_checked_against_the_fmu(tmp_path):
    """Unknown variables get the closest names; causality and unit mismatches are named."""
    path = write(tmp_path, '''
fmu = "hovercraft"
[signals.state]
x = { var = "xx", unit = "m" }
psi = { var = "psi", unit = "deg" }
[signals.actuators]
tau_u = { var = "u", channel = 0 }
''')
    with pytest.raises(ConfigError) as exc:
        FmuPlant(ensure_fmu("hovercraft", 2), load_binding(path))
    text = str(exc.value)
    assert "signals.state.x.var = 'xx': expected a variable of the FMU (closest: x" in text
    assert "signals.state.psi.unit = 'deg': expected the FMU's unit 'rad'" in text
    assert "signals.actuators.tau_u.var = 'u': expected a variable with causality in " \
           "['input'], the FMU declares 'output'" in text


def test_can_binding_is_checked_against_its_dbc(tmp_path):
    """A signal the DBC lacks is a configuration error when the binding loads, before a run."""
    rov = Path(__file__).parents[2] / "fmus" / "rov"
    text = (rov / "binding.toml").read_text()
    text = text.replace('dbc = "rov.dbc"', f'dbc = "{rov / "rov.dbc"}"')
    text = text.replace('message = "THR1_CMD", signal = "Setpoint"',
                        'message = "THR1_CMD", signal = "SetPoint"', 1)
    text = text.replace('message = "NAV_POS_XY", signal = "X"',
                        'message = "NAV_POSXY", signal = "X"', 1)
    msg = problems(write(tmp_path, text))
    assert "signals.actuators.thrust_1.signal = 'SetPoint': expected a signal of THR1_CMD" in msg
    assert "NAV_POSXY" in msg
