"""Impairments and faults in real closed-loop runs: deterministic in lockstep, and each fault
visible in the log and the result where it should be."""

from __future__ import annotations

import pytest

from hil.errors import ConfigError
from testbench.log.reader import read_log
from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario

from .test_closed_loop import _comparable

IMPAIR = '''
[link.impair.to_controller]
delay_ms = 20.0
jitter = { dist = "normal", sigma_ms = 5.0 }
loss = 0.05
duplicate = 0.05
reorder = true
[link.impair.to_plant]
delay_ms = 10.0
corrupt = { p = 0.05, bits = 1 }
outages = [[1.0, 1.3]]
'''
SHORT = {"duration = 60.0": "duration = 4.0"}


def scenario(make_scenario, extra: str, **replace):
    path = make_scenario(**{**SHORT, **replace})
    path.write_text(path.read_text() + extra)
    return load_scenario(path)


def events(out, kind=None):
    return [m.data for m in read_log(out / "log.mcap", ["/events"])
            if kind is None or m.data["kind"] == kind]


def test_impaired_lockstep_run_is_deterministic(make_scenario, tmp_path):
    s = scenario(make_scenario, IMPAIR)
    logs = []
    for i in range(2):
        run_scenario(s, tmp_path / f"r{i}", say=lambda *_: None)
        logs.append(_comparable(tmp_path / f"r{i}" / "log.mcap"))
    assert logs[0] == logs[1]
    frames = [m.data for m in read_log(tmp_path / "r0" / "log.mcap")
              if m.topic.startswith("/link/")]
    fates = {f["fate"] for f in frames}
    assert {"delivered", "dropped", "duplicated", "corrupted"} <= fates
    outage = [f for f in frames if f["reason"] == "outage"]
    assert outage and all(1.0 <= f["send_t"] < 1.3 for f in outage)
    corrupted = [f for f in frames if f["fate"] == "corrupted"]
    assert all(f["rx_ok"] is False for f in corrupted)  # the plant's CRC rejected each one
    delays = [f["deliver_t"] - f["send_t"] for f in frames
              if f["direction"] == "to_plant" and f["deliver_t"] is not None]
    assert min(delays) == pytest.approx(0.010)


def test_compute_delay_shifts_latency_by_the_fixed_delay(make_scenario, tmp_path):
    s = scenario(make_scenario, '\n[[controller_faults]]\nkind = "compute_delay"\n'
                 'fixed_ms = 30.0\n')
    r = run_scenario(s, tmp_path / "cd", say=lambda *_: None).result
    lat = r["metrics"]["timing"]["latency_ms"]
    assert lat["p50"] == pytest.approx(30.0) and lat["max"] == pytest.approx(30.0)
    assert r["metrics"]["timing"]["deadline_miss_ratio"] == 0.0


def test_kill_with_failsafe_zero_keeps_running(make_scenario, tmp_path):
    s = scenario(make_scenario, '\n[[controller_faults]]\nkind = "kill"\nt = 2.0\n'
                 '\n[failsafe]\ntimeout = 0.25\naction = "zero"\n')
    outcome = run_scenario(s, tmp_path / "kill", say=lambda *_: None)
    r = outcome.result
    assert r["verdict"] != "aborted" and r["sim_s"] == pytest.approx(4.0)
    assert r["failsafe"]["activations"] == 1 and r["failsafe"]["action"] == "zero"
    assert r["failsafe"]["windows"] == [[pytest.approx(2.15), None]]  # never released
    kinds = [e["kind"] for e in events(tmp_path / "kill")]
    assert kinds.index("controller_kill") < kinds.index("failsafe_on")
    on = events(tmp_path / "kill", "failsafe_on")[0]
    assert on["t"] == pytest.approx(1.9 + 0.25)  # last command at 1.9 s
    inputs = [m.data for m in read_log(tmp_path / "kill" / "log.mcap", ["/plant/inputs"])]
    assert inputs[-1]["source"] == "failsafe"
    assert all(v == 0.0 for v in inputs[-1]["signals"].values())


def test_pause_misses_deadlines_then_resumes(make_scenario, tmp_path):
    s = scenario(make_scenario, '\n[[controller_faults]]\nkind = "pause"\nt = 1.0\n'
                 'duration = 0.5\n')
    r = run_scenario(s, tmp_path / "pause", say=lambda *_: None).result
    assert r["verdict"] != "aborted"
    misses = [e["details"]["sample_t"] for e in events(tmp_path / "pause", "deadline_miss")]
    assert misses == pytest.approx([1.0, 1.1, 1.2, 1.3])
    inputs = [m.data for m in read_log(tmp_path / "pause" / "log.mcap", ["/plant/inputs"])]
    resumed = [(d["t"], d["sample_t"]) for d in inputs if d["t"] >= 1.5]
    # on SIGCONT it answers the newest sample queued while stopped, then the next one
    assert resumed[:2] == [pytest.approx((1.5, 1.4)), pytest.approx((1.5, 1.5))]
    assert len(inputs) == 40 - 4
    assert r["metrics"]["timing"]["deadline_misses"] == 4


@pytest.mark.parametrize(("extra", "message"), [
    ('\n[link.impair.to_plane]\nloss = 0.1\n',
     "link.impair.to_plane = {'loss': 0.1}: expected a direction: one of"),
    ('\n[link.impair.to_plant]\nloss = 1.5\n',
     "link.impair.to_plant.loss = 1.5: expected a number in [0, 1]"),
    ('\n[link.impair.to_plant]\ndelay_ms = -3\n',
     "link.impair.to_plant.delay_ms = -3: expected a number in [0, inf]"),
    ('\n[link.impair.to_plant]\noutages = [[2.0, 1.0]]\n',
     "link.impair.to_plant.outages[0] = [2.0, 1.0]: expected 0 <= start < end"),
    ('\n[link.impair.to_plant]\njitter = { dist = "cauchy" }\n',
     "link.impair.to_plant.jitter.dist = 'cauchy': expected one of ['uniform', 'normal', "
     "'lognormal', 'trace']"),
    ('\n[link.impair.to_plant]\njitter = { dist = "trace", file = "nope.txt" }\n',
     "link.impair.to_plant.jitter.file = 'nope.txt': expected an existing trace file"),
    ('\n[[controller_faults]]\nkind = "pause"\nt = 1.0\n',
     "controller_faults[0].duration = missing"),
    ('\n[failsafe]\ntimeout = 0.2\naction = "panic"\n',
     "failsafe.action = 'panic': expected one of ['hold', 'zero', 'command']"),
])
def test_bad_impairment_config_is_named(make_scenario, extra, message):
    path = make_scenario(**SHORT)
    path.write_text(path.read_text().replace("[link]", extra + "\n[link]"))
    with pytest.raises(ConfigError) as exc:
        load_scenario(path)
    assert message in str(exc.value) and str(path) in str(exc.value)


def test_realtime_factor_scales_delays_and_deadlines(make_scenario, tmp_path):
    """At twice real time a 20 ms delay is still 20 ms, and the deadline (one period of
    simulated time) is half a period of wall time. Bounds hold on a loaded machine: load
    only makes a realtime run late, so each bound sits between the right value and the
    wrong one, and the deadline misses are checked against the run's own latencies."""
    from testbench.audit.core import audit_log
    from testbench.log.schemas import TOPIC_PLANT_INPUTS

    s = scenario(make_scenario, '\n[realtime]\nfactor = 2.0\n'
                 '\n[link.impair.to_controller]\ndelay_ms = 20.0\n',
                 **{'clock = "lockstep"': 'clock = "realtime"',
                    "duration = 4.0": "duration = 2.0"})
    r = run_scenario(s, tmp_path / "rt2", say=lambda *_: None).result
    report = audit_log(tmp_path / "rt2" / "log.mcap").report
    late_ms = report["realtime"]["lateness_ms"]  # how late this run's own steps ran
    # 2 s of simulation in 1 s; 2 s if the factor were lost (half a second late: not realtime)
    assert 0.95 < r["wall_s"] < 1.5
    age = report["link"]["/link/mav0/to_controller"]["sample_age_ms"]
    assert 19.0 < age["p50"] < 35.0 + 2.0 * late_ms["p50"]  # never under 20; 40 if doubled
    timing = r["metrics"]["timing"]
    first: dict[float, float] = {}
    for m in read_log(tmp_path / "rt2" / "log.mcap", [TOPIC_PLANT_INPUTS]):
        if m.data.get("source", "controller") == "controller":
            first.setdefault(m.data["sample_t"], m.data["latency_wall_ms"])
    late = sum(1 for lat in first.values() if lat * 2.0 > 100.0)  # over 50 ms of wall time
    # a miss is exactly a sample unanswered or answered after one simulated period
    assert timing["deadline_misses"] == late + timing["samples"] - len(first)


NAN_CONTROLLER = '''
import sys
from hil.transports.mavlink.endpoint import ControllerEndpoint
args = dict(zip(sys.argv[1::2], sys.argv[2::2]))
ControllerEndpoint(args["--link"], args["--binding"]).serve(
    lambda t, s: ({"tau_u": float("nan") if t >= 0.5 else 0.3, "tau_r": 0.0}, {}))
'''


def test_a_non_finite_command_is_rejected_not_applied(make_scenario, tmp_path):
    script = tmp_path / "nan.py"
    script.write_text(NAN_CONTROLLER)
    s = scenario(make_scenario, '\n[failsafe]\ntimeout = 0.3\naction = "zero"\n', **{
        'command = ["{python}", "-m", "controllers.hovercraft_nmpc", "--reference", '
        '"{reference}"]': f'command = ["{{python}}", "{script}"]'})
    outcome = run_scenario(s, tmp_path / "nan", say=lambda *_: None)
    r = outcome.result
    assert (tmp_path / "nan" / "result.json").exists() and r["verdict"] != "error"
    invalid = [e for e in events(tmp_path / "nan", "invalid_command")]
    assert len(invalid) == 35 and "tau_u not finite" in invalid[0]["message"]
    assert r["failsafe"]["activations"] == 1  # a rejected command is no valid command
