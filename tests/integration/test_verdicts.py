"""Verdicts that cannot lie (issue 16, point 3), in real runs with real controller processes:
a run passes only if its controller took part. The built-in criteria (no death, no stall, a
command applied, deadlines mostly met) judge every run; a scenario relaxes one by name."""

from __future__ import annotations

import pytest

from testbench.log.reader import read_log
from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario

CRITERIA = "max_rmse_pos_m = 1.25\nmax_deadline_miss_ratio = 0.05"
LOOSE = "max_rmse_pos_m = 100.0"  # these runs are about the controller, not the tracking
COMMAND = ('command = ["{python}", "-m", "controllers.hovercraft_nmpc", '
           '"--reference", "{reference}"]')

NAN_CONTROLLER = '''
import sys
from hil.transports.mavlink.endpoint import ControllerEndpoint
args = dict(zip(sys.argv[1::2], sys.argv[2::2]))
ep = ControllerEndpoint(args["--link"], args["--binding"])
ep.serve(lambda t, signals: ({"tau_u": float("nan"), "tau_r": 0.0}, {}))
'''


def scenario(make_scenario, extra: str = "", criteria: str = LOOSE, duration: float = 4.0,
             **replace: str):
    path = make_scenario(**{"duration = 60.0": f"duration = {duration}", CRITERIA: criteria,
                            **replace})
    path.write_text(path.read_text() + extra)
    return load_scenario(path)


def run(s, out):
    return run_scenario(s, out, say=lambda *_: None)


def events(out, kind):
    return [m.data for m in read_log(out / "log.mcap", ["/events"]) if m.data["kind"] == kind]


KILL = '\n[[controller_faults]]\nkind = "kill"\nt = 3.6\n\n[failsafe]\ntimeout = 0.25\n' \
       'action = "zero"\n'


def test_a_kill_with_failsafe_fails_naming_the_death(make_scenario, tmp_path):
    outcome = run(scenario(make_scenario, KILL), tmp_path / "kill")
    r = outcome.result
    assert r["verdict"] == "fail" and outcome.exit_code == 1
    assert r["sim_s"] == pytest.approx(4.0)  # the failsafe carried the run to its end
    assert r["reasons"] == ["max_controller_deaths: controller.deaths = 1 > 0"]
    assert r["metrics"]["controller"] == {"commands_applied": 36, "deaths": 1, "stalls": 0}


def test_a_kill_the_scenario_allows_passes(make_scenario, tmp_path):
    s = scenario(make_scenario, KILL, criteria=LOOSE + "\nmax_controller_deaths = 1")
    r = run(s, tmp_path / "kill").result
    assert r["verdict"] == "pass" and r["reasons"] == []


def test_an_unscheduled_death_with_failsafe_fails(make_scenario, tmp_path):
    """The controller exits on its own: the loop sees it and the run fails on the failsafe."""
    quitter = tmp_path / "quit.py"
    quitter.write_text(NAN_CONTROLLER.replace(
        'lambda t, signals: ({"tau_u": float("nan"), "tau_r": 0.0}, {})',
        'lambda t, signals: sys.exit(4) if t > 1.0 else ({"tau_u": 0.5, "tau_r": 0.0}, {})'))
    s = scenario(make_scenario, '\n[failsafe]\ntimeout = 0.25\naction = "zero"\n',
                 criteria=LOOSE + "\nmax_deadline_miss_ratio = 1.0",
                 **{COMMAND: f'command = ["{{python}}", "{quitter}"]'})
    r = run(s, tmp_path / "quit").result
    assert r["verdict"] == "fail" and r["sim_s"] == pytest.approx(4.0)
    assert r["reasons"] == ["max_controller_deaths: controller.deaths = 1 > 0"]
    assert len(events(tmp_path / "quit", "controller_died")) == 1


def test_a_realtime_sigstop_without_failsafe_fails_as_a_stall(make_scenario, tmp_path):
    s = scenario(make_scenario, '\n[[controller_faults]]\nkind = "pause"\nt = 1.0\n'
                 'duration = 30.0\n', duration=10.0,
                 **{'clock = "lockstep"': 'clock = "realtime"',
                    "period = 0.1": "period = 0.1\nresponse_timeout = 1.0"})
    outcome = run(s, tmp_path / "stop")
    r = outcome.result
    assert r["verdict"] == "fail" and outcome.exit_code == 1
    assert "max_controller_stalls: controller.stalls = 1 > 0" in r["reasons"]
    assert "no answer from the controller for" in r["reasons"][-1]
    assert "controller.response_timeout = 1.0 s" in r["reasons"][-1]
    # found within about response_timeout of the stop, not at the end of the run
    assert 1.9 <= r["sim_s"] <= 2.5 and r["wall_s"] < 4.0
    stall = events(tmp_path / "stop", "controller_stall")
    assert len(stall) == 1 and 2.0 <= stall[0]["t"] <= 2.5


def test_a_run_where_no_command_is_applied_fails(make_scenario, tmp_path):
    script = tmp_path / "nan.py"
    script.write_text(NAN_CONTROLLER)
    s = scenario(make_scenario, criteria=LOOSE + "\nmax_deadline_miss_ratio = 1.0",
                 duration=2.0, **{COMMAND: f'command = ["{{python}}", "{script}"]'})
    r = run(s, tmp_path / "nan").result
    assert r["verdict"] == "fail" and r["commands"] == 0
    assert r["reasons"] == ["min_commands_applied: controller.commands_applied = 0 < 1"]
    assert len(events(tmp_path / "nan", "invalid_command")) == 20


SLOW = '\n[[controller_faults]]\nkind = "compute_delay"\nfixed_ms = 150.0\n'  # > the period


def test_the_default_deadline_bound_catches_a_late_controller(make_scenario, tmp_path):
    r = run(scenario(make_scenario, SLOW), tmp_path / "slow").result
    assert r["metrics"]["timing"]["deadline_miss_ratio"] == pytest.approx(1.0)
    assert r["verdict"] == "fail"
    assert r["reasons"] == ["max_deadline_miss_ratio: timing.deadline_miss_ratio = 1 > 0.2"]


def test_a_scenario_that_relaxes_the_deadline_bound_passes(make_scenario, tmp_path):
    s = scenario(make_scenario, SLOW, criteria=LOOSE + "\nmax_deadline_miss_ratio = 1.0")
    r = run(s, tmp_path / "slow").result
    assert r["verdict"] == "pass" and r["reasons"] == []


FAILSAFE = '\n[failsafe]\ntimeout = 0.25\naction = "zero"\n'
TIMEOUT = {"period = 0.1": "period = 0.1\nresponse_timeout = 1.0"}


def test_a_lockstep_pause_longer_than_the_timeout_is_a_stall_the_failsafe_rides(
        make_scenario, tmp_path):
    """Lockstep does not wait for a controller it stopped itself: the stall is measured in
    simulated time, and with a failsafe the run goes on to its end, and fails."""
    s = scenario(make_scenario, '\n[[controller_faults]]\nkind = "pause"\nt = 1.0\n'
                 'duration = 30.0\n' + FAILSAFE,
                 criteria=LOOSE + "\nmax_deadline_miss_ratio = 1.0", **TIMEOUT)
    r = run(s, tmp_path / "pause").result
    assert r["verdict"] == "fail" and r["sim_s"] == pytest.approx(4.0)
    assert r["reasons"] == ["max_controller_stalls: controller.stalls = 1 > 0"]
    (stall,) = events(tmp_path / "pause", "controller_stall")
    assert stall["t"] == pytest.approx(2.1)  # the first sample more than 1 s after 1.0 s


def test_a_lockstep_controller_that_hangs_is_a_stall_once(make_scenario, tmp_path):
    """A controller alive but silent: one wall-clock wait of response_timeout, then the
    failsafe holds the plant without further waits (once: not one stall per sample)."""
    script = tmp_path / "hang.py"
    script.write_text(NAN_CONTROLLER.replace(
        'lambda t, signals: ({"tau_u": float("nan"), "tau_r": 0.0}, {})',
        'lambda t, signals: (__import__("time").sleep(3600) if t > 1.0 else None)'
        ' or ({"tau_u": 0.5, "tau_r": 0.0}, {})'))
    s = scenario(make_scenario, FAILSAFE, criteria=LOOSE + "\nmax_deadline_miss_ratio = 1.0",
                 **{**TIMEOUT, COMMAND: f'command = ["{{python}}", "{script}"]'})
    r = run(s, tmp_path / "hang").result
    assert r["verdict"] == "fail" and r["sim_s"] == pytest.approx(4.0)
    assert r["reasons"] == ["max_controller_stalls: controller.stalls = 1 > 0"]
    assert r["commands"] == 11 and r["wall_s"] < 1.0 + 3.0


OUTAGE = ('\n[link.impair.to_controller]\noutages = [[1.0, 7.5]]\n\n[failsafe]\ntimeout = 0.3\n'
          'action = "zero"\n')


def test_a_link_outage_longer_than_the_response_timeout_is_no_controller_stall(
        make_scenario, tmp_path):
    """The stall clock starts with a sample the link delivers: samples lost in a 6.5 s outage
    (response_timeout 5 s) cannot be answered, and that is the link's fault, which the
    deadline misses and the failsafe show, not the controller's."""
    s = scenario(make_scenario, OUTAGE, criteria=LOOSE + "\nmax_deadline_miss_ratio = 1.0",
                 duration=9.0)
    r = run(s, tmp_path / "outage").result
    assert r["verdict"] == "pass", r["reasons"]
    assert r["metrics"]["controller"]["stalls"] == 0
    assert r["failsafe"]["activations"] >= 1 and r["metrics"]["timing"]["deadline_miss_ratio"] > 0.5
