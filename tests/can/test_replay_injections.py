"""The injections of issue 16, replayed on a running ROV's bus by another process that copies
the run's own tags: forged and replayed SYNCs as the plant, set-points with counters ahead
of the newest SYNC, older than an answer already delivered, or late, as the controller, and
spoofed set-points and a SYNC at SimTime = 1000 s as itself. None reaches an actuator
(/plant/inputs), the controller answers every sample to the end, and each is counted in
result.json and by the audit. And what the rule means for a genuine answer later than a
period: it is stale, and the plant holds its last input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil.transports.can.link import CanAddress
from testbench.audit.core import audit_log
from testbench.log.reader import read_log
from testbench.running.run import run_scenario
from testbench.scenario.schema import Scenario, load_scenario
from tests.can.spoofer import FORGED

ROOT = Path(__file__).parents[2]
ROUNDS = 40  # one every 10 SYNCs: the first 400 of the run's 800 samples, or a little later


def _scenario(tmp_path: Path, name: str, duration: float, address: str = "auto",
              extra: str = "") -> Scenario:
    text = (ROOT / "scenarios" / "rov" / f"{name}.toml").read_text()
    text = text.replace('"../../fmus', f'"{ROOT}/fmus')
    text = text.replace("duration = 60.0", f"duration = {duration}")
    text = text.replace('address = "auto"', f'address = "{address}"')
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace("[criteria]", extra + "\n[criteria]"))
    return load_scenario(path)


def test_replayed_injections_reach_no_actuator_and_are_all_counted(tmp_path: Path) -> None:
    address = CanAddress.fresh()
    scenario = _scenario(tmp_path, "rov_docking_nmpc", 8.0, str(address))
    spoofer = subprocess.Popen(
        [sys.executable, "-m", "tests.can.spoofer", "--link", str(address), "--binding",
         str(scenario.plant.binding), "--impersonate", str(ROUNDS), "--every", "10"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        r = run_scenario(scenario, tmp_path / "run", say=lambda *_: None).result
        out, err = spoofer.communicate(timeout=120)
    finally:
        if spoofer.poll() is None:
            spoofer.kill()
    assert spoofer.returncode == 0, err
    sent = json.loads(out)
    assert sent == {"as_plant": 2 * ROUNDS, "ahead": 6 * ROUNDS, "older": 6 * ROUNDS,
                    "late": 6 * ROUNDS, "foreign": 7 * ROUNDS}
    # the controller never stopped or skipped a sample, and nothing forged was applied
    assert r["verdict"] == "pass", r["reasons"]
    assert r["commands"] == r["samples"] == 800
    log = tmp_path / "run" / "log.mcap"
    inputs = [m.data for m in read_log(log, ["/plant/inputs"])]
    assert len(inputs) == 800 and all(m["source"] == "controller" for m in inputs)
    assert max(abs(v) for m in inputs for v in m["signals"].values()) <= 500.0 < FORGED
    assert r["metrics"]["tracking"]["mse"]["x"] < 1e-4
    # every injection counted in result.json: by the bus (another sender, or a frame with
    # the plant's tag it never sent) or by the thruster nodes (the set-point's counter)
    tr = r["transport"]
    assert tr["bus"]["rejected"] == {"foreign": sent["foreign"], "impersonated": sent["as_plant"]}
    setpoints = tr["port"]["setpoints"]
    assert setpoints["current"] == 6 * 800  # every genuine set-point
    assert setpoints["unmatched"] == sent["ahead"]
    assert setpoints["out_of_order"] >= sent["older"]  # "late" ones lose a race, or win it
    assert setpoints["stale"] + setpoints["out_of_order"] == sent["older"] + sent["late"]
    # and by the audit, from the log alone
    link = audit_log(log).report["link"]["/link/can0/to_plant"]
    assert link["refused"] == tr["bus"]["rejected"]
    assert link["ignored"] == {k: n for k, n in setpoints.items() if k != "current" and n}
    ignored = [m.data for m in read_log(log, ["/link/can0/to_plant"]) if "ignored" in m.data]
    assert len(ignored) == sum(link["ignored"].values())
    assert all(m["fields"]["Setpoint"] == pytest.approx(FORGED) for m in ignored)


@pytest.mark.parametrize(("clock", "delay_ms"), [("lockstep", 15.0), ("realtime", 50.0)])
def test_an_answer_later_than_a_period_is_stale_and_the_plant_holds(
        tmp_path: Path, clock: str, delay_ms: float) -> None:
    """The set-points reach the plant after the next SYNC: every one is stale (realtime: a
    step late by more than delay - period could still see one current), none is applied,
    every sample misses its deadline, and the run fails."""
    extra = f'[link.impair.to_plant]\ndelay_ms = {delay_ms}\n'
    scenario = _scenario(tmp_path, "rov_docking_bsc", 2.0, extra=extra)
    text = scenario.path.read_text().replace('clock = "lockstep"', f'clock = "{clock}"')
    scenario.path.write_text(text)
    r = run_scenario(load_scenario(scenario.path), tmp_path / "run", say=lambda *_: None).result
    setpoints = r["transport"]["port"]["setpoints"]
    delivered = sum(setpoints.values())
    # lockstep answers every sample; in realtime a loaded machine answers fewer (510 of the
    # 1,200 set-points were seen at load 13), and the claim is about those that arrive
    assert delivered > (6 * 100 if clock == "lockstep" else 6 * 10)
    assert setpoints["unmatched"] == setpoints["out_of_order"] == 0
    if clock == "lockstep":
        assert setpoints["stale"] == delivered and r["commands"] == 0
        assert [m for m in read_log(tmp_path / "run" / "log.mcap", ["/plant/inputs"])] == []
    else:
        assert setpoints["stale"] >= 0.9 * delivered
    assert r["verdict"] == "fail", r["reasons"]
    assert r["metrics"]["timing"]["deadline_misses"] >= 0.9 * r["samples"]
    link = audit_log(tmp_path / "run" / "log.mcap").report["link"]["/link/can0/to_plant"]
    assert link["ignored"] == {"stale": setpoints["stale"]}
