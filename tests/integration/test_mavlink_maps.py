"""The hovercraft NMPC, unchanged, over other standard messages: LOCAL_POSITION_NED and
ATTITUDE each sample (ATTITUDE marks it), HIL_GPS every 5th; the controller gets `u v`
back derived from the NED velocity and tracks as it does over ODOMETRY."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from testbench.cli import main as cli_main
from testbench.log.reader import read_log

ROOT = Path(__file__).parents[2]
MAPS = """
[mavlink]
state = ["LOCAL_POSITION_NED", "ATTITUDE", "HIL_GPS"]
sample = "ATTITUDE"
every = { HIL_GPS = 5 }
origin = { lat = 47.397742, lon = 8.545594, alt = 488.0 }
"""


def _run(make_scenario, tmp_path: Path, name: str, binding: Path | None, **more) -> dict:
    replace = {"duration = 60.0": "duration = 20.0", **more}
    if binding is not None:
        replace[f'binding = "{ROOT}/fmus/hovercraft/binding.toml"'] = f'binding = "{binding}"'
    path = make_scenario(**replace)
    cli_main(["run", str(path), "--out", str(tmp_path / name)])
    return json.loads((tmp_path / name / "result.json").read_text())


def test_nmpc_over_local_position_attitude_and_gps(make_scenario, tmp_path, capsys) -> None:
    binding = tmp_path / "binding.toml"
    text = (ROOT / "fmus" / "hovercraft" / "binding.toml").read_text()
    binding.write_text(text + MAPS)
    maps = _run(make_scenario, tmp_path, "maps", binding)
    base = _run(make_scenario, tmp_path, "base", None)
    assert maps["verdict"] == "pass", maps["reasons"]
    assert maps["commands"] == maps["samples"] == 200
    carried = maps["transport"]["messages"]["carried_by"]
    assert carried["state.u"] == "derived from LOCAL_POSITION_NED + ATTITUDE"
    assert carried["state.psi"] == "ATTITUDE.yaw"
    # float32 in other fields, the same state: the same tracking to a millimetre
    assert maps["metrics"]["tracking"]["rmse_pos_m"] == pytest.approx(
        base["metrics"]["tracking"]["rmse_pos_m"], abs=1e-3)
    kinds: dict[str, int] = {}
    for m in read_log(tmp_path / "maps" / "log.mcap"):
        if m.topic == "/link/mav0/to_controller":
            kinds[m.data["msg_type"]] = kinds.get(m.data["msg_type"], 0) + 1
            if m.data.get("is_sample"):
                assert m.data["msg_type"] == "ATTITUDE"
    assert kinds["ATTITUDE"] == kinds["LOCAL_POSITION_NED"] == 200 and kinds["HIL_GPS"] == 40
    assert "ODOMETRY" not in kinds
    # the audit finds the sample in ATTITUDE (a millisecond stamp) from the log alone
    cli_main(["audit", str(tmp_path / "maps" / "log.mcap"), "--json",
              str(tmp_path / "audit.json")])
    link = json.loads((tmp_path / "audit.json").read_text())["link"]["/link/mav0/to_controller"]
    assert link["sample_age_ms"]["n"] == 200 and link["lost"] == 0


def test_lost_parts_of_a_sample_leave_held_values(make_scenario, tmp_path, capsys) -> None:
    """5 % loss both ways: a lost LOCAL_POSITION_NED or HIL_GPS leaves the controller its
    last values, a lost marker is a sample never answered; the loop goes on as over
    ODOMETRY."""
    binding = tmp_path / "binding.toml"
    binding.write_text((ROOT / "fmus" / "hovercraft" / "binding.toml").read_text() + MAPS)
    r = _run(make_scenario, tmp_path, "loss", binding,
             **{"[criteria]": "[link.impair.to_controller]\nloss = 0.05\n"
                              "[link.impair.to_plant]\nloss = 0.05\n[criteria]"})
    frames = r["metrics"]["timing"]["frames"]
    assert frames["to_controller"].get("dropped", 0) > 0
    assert r["commands"] < r["samples"] == 200
    assert r["metrics"]["tracking"]["rmse_pos_m"] < 2.0
