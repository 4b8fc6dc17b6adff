"""`hilbench inspect`: table and JSON for the built-in hovercraft and a CasADi FMU; the
binding template loads, matches the FMU, and runs after its signals are renamed."""

from __future__ import annotations

import json
from pathlib import Path

from hil.binding import load_binding
from hil.fmu.plant import FmuPlant
from tests.byo.test_bad_input import cli

ROOT = Path(__file__).parents[2]


def test_inspect_builtin_hovercraft_table_and_json() -> None:
    from fmus.build import ensure_fmu

    fmu = ensure_fmu("hovercraft", 3)
    table = cli("inspect", str(fmu))
    assert table.returncode == 0, table.stderr
    assert "FMI 3.0" in table.stdout and "co-simulation" in table.stdout
    assert "stepSize=0.01" in table.stdout
    row = next(line for line in table.stdout.splitlines() if line.startswith("tau_u "))
    assert row.split()[:5] == ["tau_u", "input", "continuous", "Float64", "N"]
    info = json.loads(cli("inspect", str(fmu), "--json").stdout)
    assert info["fmi_version"] == "3.0" and info["kinds"] == ["cs"]
    assert info["interfaces"]["cs"]["binary_present"] is True
    assert info["default_experiment"]["stopTime"] == 20.0
    wind = next(v for v in info["variables"] if v["name"] == "wind_on")
    assert (wind["causality"], wind["variability"], wind["start"]) == ("parameter", "tunable",
                                                                      "0.0")


def test_inspect_casadi_fmu_json(byo_fmus) -> None:
    info = json.loads(cli("inspect", str(byo_fmus["ball3"]), "--json").stdout)
    assert info["generation_tool"] == "CasADi" and info["kinds"] == ["me"]
    assert info["number_of_continuous_states"] == 2
    assert info["number_of_event_indicators"] == 1
    assert any("is not defined" in w for w in info["warnings"])  # units without definitions
    e = next(v for v in info["variables"] if v["name"] == "e")
    assert e["description"] == "coefficient of restitution" and e["start"] == "0.8"
    h = next(v for v in info["variables"] if v["name"] == "h")
    assert h["continuous_state"] and h["unit"] == "m"
    only = cli("inspect", str(byo_fmus["ball3"]), "--causality", "parameter").stdout
    assert "restitution" in only and "height" not in only


def test_binding_template_round_trip(tmp_path, byo_fmus) -> None:
    """The template loads and matches the FMU as written; renamed, it drives the NMPC."""
    fmu = byo_fmus["boat3"]
    template = tmp_path / "boat.toml"
    done = cli("inspect", str(fmu), "--binding-template", str(template))
    assert done.returncode == 0, done.stderr
    text = template.read_text()
    assert "tau_u = { var = \"tau_u\", unit = \"N\", channel = 0" in text
    assert '# x = { var = "x", unit = "m" }  # continuous state (local)' in text
    assert '# m = { var = "m" }  # tunable' in text
    binding = load_binding(template)
    FmuPlant(binding.fmu_path(), binding).close()  # binding checks pass
    # fill in: bind the states the contract needs, scale the actuators, name a parameter
    for n in ("x", "y", "psi", "u", "v", "r"):
        text = text.replace(f"# {n} = {{ var", f"{n} = {{ var")
    text = text.replace("scale = 1.0, limits = [-1.0, 1.0] }  # surge",
                        "scale = 1.5, limits = [-1.5, 1.5] }  # surge")
    text = text.replace("scale = 1.0, limits = [-1.0, 1.0] }  # yaw",
                        "scale = 2.0, limits = [-2.0, 2.0] }  # yaw")
    text = text.replace('# m = { var = "m" }', 'mass = { var = "m" }')
    template.write_text(text)
    binding = load_binding(template)
    assert set(binding.state) == {"speed", "x", "y", "psi", "u", "v", "r"}
    assert binding.actuators["tau_u"].scale == 1.5 and binding.parameters["mass"].var == "m"
    from tests.byo.test_closed_loop import _run, scenario

    result = _run(tmp_path, scenario(tmp_path, "from-template", template, "mass = 2.5"))
    assert result["verdict"] == "pass", result["reasons"]
