"""A real controller process over real UDP closing the loop on a real FMU, read back from MCAP."""

from __future__ import annotations

import json
import sys
import time

import pytest
from mcap.reader import make_reader

from hil.fmu.plant import FmuPlant
from testbench.cli import main as cli_main
from testbench.log.reader import read_log
from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario

CONTRACT = ["scenario", "verdict", "reasons", "seed", "clock", "sim_s", "wall_s",
            "realtime_factor"]


def test_lockstep_closed_loop_tracks_and_logs(make_scenario, tmp_path, capsys):
    path = make_scenario(**{"duration = 60.0": "duration = 20.0"})
    code = cli_main(["run", str(path), "--out", str(tmp_path / "run")])
    out = capsys.readouterr().out
    result = json.loads((tmp_path / "run" / "result.json").read_text())
    assert code == (0 if result["verdict"] == "pass" else 1)
    assert "verdict" in out and "MSE x, y, psi" in out
    for key in CONTRACT:
        assert key in result
    assert result["clock"] == "lockstep" and result["sim_s"] == pytest.approx(20.0)
    m = result["metrics"]
    # the paper's DMPC (Np = 8, R on absolute thrust) trails the lemniscate: 1.07 m measured
    assert m["tracking"]["rmse_pos_m"] < 1.25
    assert m["timing"]["deadline_miss_ratio"] == 0.0
    assert m["timing"]["solve_ms"]["p50"] > 0
    assert m["timing"]["frames"]["dropped"] == 0
    assert m["control"]["commands"] == 200 == result["samples"]
    assert result["controller"]["pid"] > 0

    with open(tmp_path / "run" / "log.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic for c in summary.channels.values()}
        assert {"/plant/state", "/plant/inputs", "/controller/telemetry", "/timing/step",
                "/link/mav0/to_controller", "/link/mav0/to_plant"} <= topics
        assert {a.name for a in reader.iter_attachments()} >= {"scenario.toml",
                                                               "modelDescription.xml"}
        kinds = {}
        for _, channel, message in reader.iter_messages(topics=["/link/mav0/to_controller",
                                                                "/link/mav0/to_plant"]):
            d = json.loads(message.data)
            kinds.setdefault((channel.topic, d["msg_type"]), []).append(d)
    odo = kinds[("/link/mav0/to_controller", "ODOMETRY")]
    cmd = kinds[("/link/mav0/to_plant", "HIL_ACTUATOR_CONTROLS")]
    assert len(odo) == len(cmd) == 200
    # every command answers the sample with the same time_usec, in order
    assert [o["fields"]["time_usec"] for o in odo] == [c["fields"]["time_usec"] for c in cmd]
    assert odo[0]["fields"]["frame_id"] == 1 and odo[0]["fields"]["child_frame_id"] == 12
    assert all(-1.0 <= v <= 1.0 for c in cmd for v in c["fields"]["controls"])
    assert ("/link/mav0/to_plant", "NAMED_VALUE_FLOAT") in kinds
    assert ("/link/mav0/to_controller", "HEARTBEAT") in kinds


WALL_KEYS = {"wall_s", "send_wall_s", "deliver_wall_s", "latency_wall_ms", "step_wall_ms"}


def _comparable(path):
    """Log content without wall-clock fields: the solve time the controller measured and the
    process id and free port the operating system gave this run. The controller's start-up
    announcement (BOOT) and the MAVLink seq numbers that count it stay: a controller the
    testbench started says BOOT once (`hil.endpoint.TESTBENCH_ANNOUNCE_S`)."""
    out = []
    for m in read_log(path):
        d = {k: v for k, v in m.data.items() if k not in WALL_KEYS}
        if d.get("kind") == "controller_started":
            d.pop("details")
            d.pop("message")
        if d.get("name") == "solve_ms":
            d.pop("value")
        if d.get("msg_type") == "NAMED_VALUE_FLOAT":
            d.pop("raw", None)
            if d["fields"]["name"] == "solve_ms":
                d["fields"].pop("value")
        out.append((m.topic, m.log_time_s, json.dumps(d, sort_keys=True)))
    return out


def test_lockstep_is_deterministic(make_scenario, tmp_path, monkeypatch):
    """The second run's FMU takes 1.5 s longer to set up: the controller is up and waiting
    for its first sample meanwhile, which must not show in the log (its BOOT said once)."""
    path = make_scenario(**{"duration = 60.0": "duration = 5.0"})
    setup = FmuPlant.setup

    def slow_setup(self, *args, **kwargs):
        time.sleep(1.5)
        return setup(self, *args, **kwargs)
    logs = []
    for i in range(2):
        if i == 1:
            monkeypatch.setattr(FmuPlant, "setup", slow_setup)
        run_scenario(load_scenario(path), tmp_path / f"r{i}", say=lambda *_: None)
        logs.append(_comparable(tmp_path / f"r{i}" / "log.mcap"))
    assert len(logs[0]) > 1000
    assert logs[0] == logs[1]


def test_fmi3_plant_gives_the_fmi2_trajectory(make_scenario, tmp_path):
    states = []
    for version in (2, 3):
        path = make_scenario(**{"duration = 60.0": "duration = 3.0",
                                "step = 0.005": f"step = 0.005\nfmi_version = {version}"})
        run_scenario(load_scenario(path), tmp_path / f"v{version}", say=lambda *_: None)
        states.append([m.data["signals"] for m in read_log(tmp_path / f"v{version}" /
                                                           "log.mcap", ["/plant/state"])])
    assert len(states[0]) == 601 and states[0] == states[1]


def test_realtime_run_records_every_step(make_scenario, tmp_path):
    path = make_scenario(**{"duration = 60.0": "duration = 2.0",
                            'clock = "lockstep"': 'clock = "realtime"'})
    outcome = run_scenario(load_scenario(path), tmp_path / "rt", say=lambda *_: None)
    r = outcome.result
    assert r["verdict"] in ("pass", "fail") and r["clock"] == "realtime"
    steps = list(read_log(tmp_path / "rt" / "log.mcap", ["/timing/step"]))
    assert [s.data["k"] for s in steps] == list(range(400))
    assert all("lateness_ms" in s.data and "overrun" in s.data for s in steps)
    assert r["wall_s"] >= 2.0  # paced by the wall clock, not faster
    assert r["metrics"]["timing"]["latency_ms"]["p50"] > 0


def test_dead_controller_gives_error_verdict(make_scenario, tmp_path):
    path = make_scenario(**{'command = ["{python}", "-m", "controllers.hovercraft_nmpc", '
                            '"--reference", "{reference}"]':
                            f'command = ["{sys.executable}", "-c", "import sys; '
                            f'print(\'boom\'); sys.exit(3)"]'})
    outcome = run_scenario(load_scenario(path), tmp_path / "dead", say=lambda *_: None)
    assert outcome.result["verdict"] == "error" and outcome.exit_code == 1
    reason = outcome.result["reasons"][0]
    assert "exited with code 3 before its first HEARTBEAT" in reason and "boom" in reason
    assert (tmp_path / "dead" / "log.mcap").exists()


QUITTER = '''
import sys
from hil.transports.mavlink.endpoint import ControllerEndpoint
args = dict(zip(sys.argv[1::2], sys.argv[2::2]))
ep = ControllerEndpoint(args["--link"], args["--binding"])
answered = 0
def step(t, signals):
    global answered
    answered += 1
    if answered > 12:
        sys.exit(4)  # dies mid-run, without answering sample 12
    return {"tau_u": 0.5, "tau_r": 0.0}, {}
ep.serve(step)
'''


def test_controller_dying_mid_run_fails_with_reason(make_scenario, tmp_path):
    """No failsafe: the death ends the run, and the verdict is the controller's fail (with
    the built-in criterion and the loop's account), not `aborted` (stopped from outside)."""
    script = tmp_path / "quitter.py"
    script.write_text(QUITTER)
    path = make_scenario(**{'command = ["{python}", "-m", "controllers.hovercraft_nmpc", '
                            '"--reference", "{reference}"]':
                            f'command = ["{{python}}", "{script}"]'})
    outcome = run_scenario(load_scenario(path), tmp_path / "quit", say=lambda *_: None)
    r = outcome.result
    assert r["verdict"] == "fail" and outcome.exit_code == 1
    assert "max_controller_deaths: controller.deaths = 1 > 0" in r["reasons"]
    assert "the controller process ended (exited with code 4) at t = 1.200 s" in r["reasons"][-1]
    assert r["commands"] == 12 and r["sim_s"] == pytest.approx(1.2)
    events = [m.data for m in read_log(tmp_path / "quit" / "log.mcap", ["/events"])]
    assert events[-1]["kind"] == "abort"
    inputs = [m.data for m in read_log(tmp_path / "quit" / "log.mcap", ["/plant/inputs"])]
    assert len(inputs) == 12 and inputs[0]["signals"]["tau_u"] == pytest.approx(0.5)
