"""DMPC, ETMPC and EANMPC through real `hilbench run`s: calibration from a DMPC run's log,
events fewer than samples, the held input visible in /plant/inputs, horizon bounds."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from controllers.hovercraft import calibrate
from controllers.hovercraft.event import threshold
from testbench.cli import main as cli_main
from testbench.log.reader import read_log

ROOT = Path(__file__).parents[2]


def _scenario(tmp_path: Path, name: str, duration: float, calib: Path | None = None,
              extra: str = "") -> Path:
    text = (ROOT / "scenarios" / "etmpc" / f"{name}.toml").read_text()
    text = text.replace('"../../fmus', f'"{ROOT}/fmus')
    text = text.replace("duration = 100.0", f"duration = {duration}")
    if calib is not None:
        text = text.replace('"calib_case1_ourwave.json"', f'"{calib}"')
    if extra:
        text = text.replace('"--mode"', f'{extra}, "--mode"')
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def _run(path: Path, out: Path) -> dict:
    cli_main(["run", str(path), "--out", str(out)])
    return json.loads((out / "result.json").read_text())


def _telemetry(log: Path) -> dict[str, dict[float, float]]:
    out: dict[str, dict[float, float]] = {}
    for m in read_log(log, ("/controller/telemetry",)):
        out.setdefault(m.data["name"], {})[m.data["sample_t"]] = m.data["value"]
    return out


@pytest.fixture(scope="module")
def calibration(tmp_path_factory) -> tuple[Path, dict]:
    """A 10 s DMPC run, and the calibrate command's file from its log."""
    tmp = tmp_path_factory.mktemp("calib")
    result = _run(_scenario(tmp, "case1_dmpc", 10.0), tmp / "dmpc")
    out = tmp / "calib.json"
    assert calibrate.main([str(tmp / "dmpc"), "--reference", "case1", "--out", str(out)]) == 0
    return out, result


def test_dmpc_solves_at_every_sample(calibration):
    _, result = calibration
    c = result["metrics"]["control"]
    assert c["events"] == 100 == result["samples"] and c["event_ratio"] == 1.0
    assert c["horizon"] == {"mean": 8.0, "min": 8.0, "max": 8.0}
    assert c["inter_event_s"]["max"] == pytest.approx(0.1)
    assert c["solve_total_s"] > 0 and c["step_total_s"] >= c["solve_total_s"]


def test_calibration_file_is_what_the_controller_uses(calibration, tmp_path):
    calib, _ = calibration
    cal = json.loads(calib.read_text())
    assert cal["samples"] >= 98 and cal["mu"] > cal["one_step_error_p50"] > 0
    assert cal["L_p"] > 0 and cal["eps"] > 0
    result = _run(_scenario(tmp_path, "case1_etmpc", 10.0, calib), tmp_path / "et")
    tel = _telemetry(tmp_path / "et" / "log.mcap")
    eta = threshold(2.0, cal["mu"], cal["L_p"], 0.1)
    assert all(v == pytest.approx(eta, rel=1e-6) for v in tel["eta"].values())  # float32
    c = result["metrics"]["control"]
    assert result["verdict"] == "pass"
    assert 0 < c["events"] < result["samples"] == 100
    assert c["events"] == len(tel["solve_ms"])  # solver telemetry only on events
    assert c["inter_event_s"]["max"] > 0.1

    # between events the plant receives the event's input again, sample after sample
    inputs = {m.data["sample_t"]: m.data["signals"]
              for m in read_log(tmp_path / "et" / "log.mcap", ("/plant/inputs",))}
    times = sorted(inputs)
    held = 0
    for prev, t in zip(times, times[1:], strict=False):
        if tel["event"][t] == 0.0:
            assert inputs[t] == inputs[prev]
            held += 1
        assert tel["deviation"][t] < eta or tel["event"][t] == 1.0
    assert held == 100 - c["events"]


def test_eanmpc_horizon_within_bounds(calibration, tmp_path):
    calib, _ = calibration
    path = _scenario(tmp_path, "case1_eanmpc", 10.0, calib)
    text = path.read_text().replace('"--np-min", "8", "--np-max", "16"',
                                    '"--np-min", "4", "--np-max", "12"')
    path.write_text(text)
    result = _run(path, tmp_path / "ea")
    h = result["metrics"]["control"]["horizon"]
    assert 4 <= h["min"] <= h["mean"] <= h["max"] <= 12
    horizons = set(_telemetry(tmp_path / "ea" / "log.mcap")["horizon"].values())
    assert horizons <= set(range(4, 13)) and len(horizons) > 1


def test_bad_calibration_is_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"mu": 0.1}')
    from controllers.hovercraft.__main__ import main

    assert main(["--link", "udp:127.0.0.1:9", "--binding", "x", "--mode", "etmpc",
                 "--calibration", str(bad)]) == 2
