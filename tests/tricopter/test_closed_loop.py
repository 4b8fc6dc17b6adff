"""`hilbench run` of a short tricopter scenario with the real controller process: PX4's
offboard attitude interface over MAVLink (ODOMETRY in, SET_ATTITUDE_TARGET out), the NMHE
learning the mass through a payload drop, every command answering its sample."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from testbench.cli import main as cli_main
from testbench.log.reader import read_log

ROOT = Path(__file__).parents[2]


def short_scenario(tmp_path: Path) -> Path:
    """payload_drop_nmhe cut to 4 s with all 457 g dropped at 1.5 s."""
    text = (ROOT / "scenarios" / "tricopter" / "payload_drop_nmhe.toml").read_text()
    text = text.replace('"../../fmus', f'"{ROOT}/fmus').replace("duration = 36.0",
                                                                 "duration = 4.0")
    head, _, _ = text.partition("# the four blocks")
    head += ('[[events]]\nt = 1.5\nsignal = "parameters.payload"\naction = "set"\n'
             'value = 0.0\n\n[criteria]\nmax_rmse_pos_m = 0.6\n')
    path = tmp_path / "tri_short.toml"
    path.write_text(head)
    return path


def test_closed_loop_run_learns_the_drop(tmp_path: Path, capsys) -> None:
    code = cli_main(["run", str(short_scenario(tmp_path)), "--out", str(tmp_path / "run")])
    capsys.readouterr()
    result = json.loads((tmp_path / "run" / "result.json").read_text())
    assert code == 0 and result["verdict"] == "pass", result["reasons"]
    assert result["samples"] == 400 == result["metrics"]["control"]["commands"]
    tracking = result["metrics"]["tracking"]
    assert {"x", "y", "z"} <= set(tracking["mse"])  # z is tracked
    assert tracking["mse"]["z"] < 0.01
    m_hat = {}
    kinds = set()
    for m in read_log(tmp_path / "run" / "log.mcap",
                      ["/controller/telemetry", "/link/mav0/to_plant"]):
        if m.topic == "/controller/telemetry" and m.data["name"] == "m_hat":
            m_hat[m.data["sample_t"]] = m.data["value"]
        elif m.topic == "/link/mav0/to_plant":
            kinds.add(m.data["msg_type"])
    assert "SET_ATTITUDE_TARGET" in kinds
    before = [v for t, v in m_hat.items() if 1.0 <= t < 1.5]
    after = [v for t, v in m_hat.items() if t >= 3.5]
    assert sum(before) / len(before) == pytest.approx(1.899, abs=0.03)
    assert sum(after) / len(after) == pytest.approx(1.442, abs=0.04)
