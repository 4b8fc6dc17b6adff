"""SIGINT and SIGTERM of `hilbench run` end the run as `aborted`: a closed, indexed log, a
result.json naming the signal, exit 1, and the controller stopped."""

from __future__ import annotations

import json
import signal

import pytest

from testbench.log.reader import read_log, scan_log

from .lifecycle_helpers import controller_pids, hilbench, kill_leftovers, running, wait_for_steps


@pytest.mark.parametrize(("sig", "clock"), [
    (signal.SIGINT, "realtime"), (signal.SIGTERM, "realtime"),
    (signal.SIGINT, "lockstep"), (signal.SIGTERM, "lockstep"),
])
def test_a_stop_signal_aborts_the_run_cleanly(make_scenario, tmp_path, sig, clock):
    scenario = make_scenario(**{'clock = "lockstep"': f'clock = "{clock}"'})
    out = tmp_path / "run"
    proc = hilbench("run", str(scenario), "--out", str(out))
    wait_for_steps(proc, out / "log.mcap", 200)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    pids = controller_pids(out / "log.mcap")
    try:
        assert proc.returncode == 1, (stdout, stderr)
        assert "Traceback" not in stderr + stdout
        summary = scan_log(out / "log.mcap")
        assert summary.closed and not summary.truncated and not summary.skipped
        result = json.loads((out / "result.json").read_text())
        assert result["verdict"] == "aborted"
        assert any(f"interrupted by {sig.name}" in r for r in result["reasons"])
        assert 0 < result["sim_s"] < 60.0
        steps = [m.data["k"] for m in read_log(out / "log.mcap", ["/timing/step"])]
        assert steps == list(range(len(steps))) and len(steps) >= 200
        assert pids and not any(running(pid) for pid in pids)
        assert "ABORTED" in stdout
    finally:
        kill_leftovers(pids)


CHATTY = '''
import sys
from hil.transports.mavlink.endpoint import ControllerEndpoint
args = dict(zip(sys.argv[1::2], sys.argv[2::2]))
print("chatty controller: up", file=sys.stderr, flush=True)
ep = ControllerEndpoint(args["--link"], args["--binding"])
ep.serve(lambda t, signals: ({"tau_u": 0.1, "tau_r": 0.0}, {}))
'''


def test_a_stop_signal_is_aborted_even_when_the_controller_said_something(
        make_scenario, tmp_path):
    """The controller's last output goes with the abort, and the verdict stays `aborted`."""
    script = tmp_path / "chatty.py"
    script.write_text(CHATTY)
    scenario = make_scenario(**{
        'command = ["{python}", "-m", "controllers.hovercraft_nmpc", "--reference", '
        '"{reference}"]': f'command = ["{{python}}", "{script}"]'})
    out = tmp_path / "run"
    proc = hilbench("run", str(scenario), "--out", str(out))
    wait_for_steps(proc, out / "log.mcap", 200)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    pids = controller_pids(out / "log.mcap")
    try:
        result = json.loads((out / "result.json").read_text())
        assert result["verdict"] == "aborted", result["reasons"]
        assert "chatty controller: up" in result["reasons"][-1]
        assert proc.returncode == 1 and "Traceback" not in stderr + stdout
    finally:
        kill_leftovers(pids)
