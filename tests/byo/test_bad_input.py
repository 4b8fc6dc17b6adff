"""Every kind of bad plant input ends in a precise message: exit 2 (load/config) or an `error`
verdict with the FMU's log (runtime), never a traceback."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from hil.binding import load_binding
from hil.errors import ConfigError
from testbench.running.plant_setup import check_contract, contract_problems, resolve_parameter
from tests.byo.conftest import BOAT_ACTUATORS, boat_binding, need, write_binding
from tests.byo.test_closed_loop import scenario

ROOT = Path(__file__).parents[2]
MAVLINK_CONTRACT = ["x", "y", "psi", "u", "v", "r"]


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "testbench.cli", *args], capture_output=True,
                          text=True, timeout=120, cwd=cwd or ROOT, check=False)


def expect_exit2(done: subprocess.CompletedProcess, *needles: str) -> None:
    assert done.returncode == 2, done.stdout + done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    for needle in needles:
        assert needle in done.stderr, done.stderr


def _rezip(src: Path, dst: Path, drop=(), replace: dict | None = None) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.namelist():
            if any(item.startswith(d) for d in drop):
                continue
            data = (replace or {}).get(item, zin.read(item))
            zout.writestr(item, data)
    return dst


@pytest.fixture
def broken(tmp_path, byo_fmus) -> dict[str, Path]:
    good = byo_fmus["boat3"]
    text = tmp_path / "notes.fmu"
    text.write_text("not a zip\n")
    nomd = tmp_path / "nomd.fmu"
    with zipfile.ZipFile(nomd, "w") as z:
        z.writestr("sources/boat.c", "int x;\n")
    return {
        "not_zip": text, "no_md": nomd,
        "bad_xml": _rezip(good, tmp_path / "badxml.fmu",
                          replace={"modelDescription.xml": b"<fmiModelDescription fmiVer"}),
        "no_binary": _rezip(good, tmp_path / "nobin.fmu", drop=("binaries/",)),
    }


@pytest.mark.parametrize("case,needle", [
    ("not_zip", "not an FMU (an FMU is a zip archive"),
    ("no_md", "has no modelDescription.xml"),
    ("bad_xml", "modelDescription.xml does not parse"),
    ("no_binary", "no platform binary for this machine: binaries/x86_64-linux/boat.so is "
                  "missing; it has no binaries at all (it ships sources/"),
])
def test_broken_fmus_inspect_and_run_exit_2(tmp_path, broken, case, needle) -> None:
    fmu = broken[case]
    if case != "no_binary":  # inspect still describes an FMU without this platform's binary
        expect_exit2(cli("inspect", str(fmu)), needle)
    binding = boat_binding(tmp_path / f"{case}.toml", fmu)
    expect_exit2(cli("run", str(scenario(tmp_path, case, binding)), "--out",
                     str(tmp_path / "out")), needle)


def test_binding_problems_are_all_reported(tmp_path, byo_fmus) -> None:
    """Unknown variable (closest names), causality, unit, scale zero, min > max: one message."""
    fmu = byo_fmus["boat3"]
    actuators = BOAT_ACTUATORS.replace('scale = 1.5', 'scale = 0').replace(
        "[-2.0, 2.0]", "[2.0, -2.0]")
    bad = write_binding(tmp_path / "bad.toml", fmu, {"x": "x", "y": "yy", "psi": "psi",
                                                     "u": "u", "v": "v", "r": "r"},
                        actuators + '\nspeed = { var = "speed", channel = 2 }')
    done = cli("run", str(scenario(tmp_path, "bad", bad)))
    expect_exit2(done, "signals.actuators.tau_u.scale = 0: expected a non-zero number",
                 "signals.actuators.tau_r.limits = [2.0, -2.0]: expected min <= max")
    # binding-file problems come first; with those fixed the FMU checks speak
    bad = write_binding(tmp_path / "bad2.toml", fmu, {"x": "x", "y": "yy", "psi": "psi",
                                                      "u": "u", "v": "v", "r": "r"},
                        BOAT_ACTUATORS.replace('unit = "N",', 'unit = "kN",')
                        + '\nspeed = { var = "speed", channel = 2 }')
    done = cli("run", str(scenario(tmp_path, "bad2", bad)))
    expect_exit2(done,
                 "signals.state.y.var = 'yy': expected a variable of the FMU (closest: y",
                 "signals.actuators.speed.var = 'speed': expected a variable with causality "
                 "in ['input'], the FMU declares 'output'",
                 "signals.actuators.tau_u.unit = 'kN': expected the FMU's unit 'N' for tau_u")


def test_contract_check_names_the_missing_signals(tmp_path, byo_fmus) -> None:
    binding = load_binding(write_binding(tmp_path / "b.toml", byo_fmus["boat3"],
                                         {"x": "x", "y": "y", "yaw": "psi"}, BOAT_ACTUATORS))
    problems = contract_problems(MAVLINK_CONTRACT + ["tau_u"], binding, "s.toml")
    assert [p.key for p in problems] == ["signals.state.psi", "signals.state.u",
                                         "signals.state.v", "signals.state.r"]
    assert "controller.requires in s.toml" in str(problems[0])
    with pytest.raises(ConfigError):
        check_contract(MAVLINK_CONTRACT, binding)
    check_contract(["x", "y", "yaw", "tau_r"], binding)


def test_unknown_scenario_parameter_and_sweepable_parameters(tmp_path, byo_fmus) -> None:
    from hil.fmu.model_description import open_model_description

    fmu = byo_fmus["boat3"]
    binding = load_binding(boat_binding(tmp_path / "b.toml", fmu))
    md, _ = open_model_description(fmu)
    assert resolve_parameter("mass", binding, md) == ("m", "")  # binding name
    assert resolve_parameter("m", binding, md) == ("m", "")  # FMU name
    var, expected = resolve_parameter("speed", binding, md)
    assert var is None and "causality 'output'" in expected
    var, expected = resolve_parameter("mas", binding, md)
    assert var is None and "closest: mass" in expected
    done = cli("run", str(scenario(tmp_path, "p", tmp_path / "b.toml", "mas = 2.0")))
    expect_exit2(done, "plant.parameters.mas = 2.0: expected a parameter of the binding or "
                       "the FMU (closest: mass")


def _runtime(tmp_path: Path, binding: Path, params: str = "") -> dict:
    done = cli("run", str(scenario(tmp_path, "rt", binding, params)), "--out",
               str(tmp_path / "out"))
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 1, done.stdout + done.stderr
    assert (tmp_path / "out" / "log.mcap").stat().st_size > 0
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert result["verdict"] == "error"
    return result


def test_nan_output_is_an_error_verdict(tmp_path, byo_fmus) -> None:
    """The CasADi `drain` FMU's y = sqrt(x) turns NaN after 1 s."""
    b = write_binding(tmp_path / "nan.toml", byo_fmus["nan3"],
                      {n: "y" for n in MAVLINK_CONTRACT}, BOAT_ACTUATORS,
                      solver='method = "rk4"')
    reason = _runtime(tmp_path, b)["reasons"][0]
    assert "output y is nan at t = 1.0" in reason, reason


def test_runtime_fmu_errors_give_error_verdicts_with_the_fmu_log(tmp_path, byo_fmus) -> None:
    # 1. exitInitializationMode refuses the parameters (built-in hovercraft, its own log)
    binding = ROOT / "fmus" / "hovercraft" / "binding.toml"
    result = _runtime(tmp_path, binding, "uncertainty = -2.0")
    assert "exitInitializationMode failed" in result["reasons"][0]
    assert "Invalid parameters: uncertainty must be > -1" in result["reasons"][0]


def test_dostep_error_carries_the_fmu_log(tmp_path, byo_fmus) -> None:
    fmu = need(byo_fmus, "failing2")
    b = write_binding(tmp_path / "f.toml", fmu, {n: "y" for n in MAVLINK_CONTRACT},
                      BOAT_ACTUATORS)
    result = _runtime(tmp_path, b)
    reason = result["reasons"][0]
    assert "doStep failed at t = 0.200000 s" in reason, reason
    assert "pump pressure out of range: 12.5 bar" in reason, reason
    assert result["fmu_log"] and result["fmu_log_dropped"] == 0  # under LOG_LIMIT: all kept


def test_a_binary_that_will_not_load_with_a_relative_out(tmp_path, byo_fmus) -> None:
    """fmpy changes into the binary's folder to load it and stays there when loading fails:
    the run still writes its result into the relative --out it was given."""
    good = byo_fmus["boat3"]
    with zipfile.ZipFile(good) as z:
        so = next(n for n in z.namelist() if n.endswith(".so"))
    bad = _rezip(good, tmp_path / "garbled.fmu", replace={so: b"\x7fELF not really"})
    b = boat_binding(tmp_path / "g.toml", bad)
    done = cli("run", str(scenario(tmp_path, "garbled", b)), "--out", "rel-out", cwd=tmp_path)
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode == 1, done.stdout + done.stderr
    result = json.loads((tmp_path / "rel-out" / "result.json").read_text())
    assert result["verdict"] == "error"
    assert "cannot load the platform binary" in result["reasons"][0]
