"""No orphans: a SIGKILLed `hilbench run` takes its controller with it, and the next run on the
same pinned address hears only its own controller."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

from testbench.log.reader import read_log

from .lifecycle_helpers import (
    controller_pids,
    free_port,
    hilbench,
    kill_leftovers,
    running,
    wait_for_steps,
)


def _kill_mid_run(scenario: Path, out: Path) -> list[int]:
    proc = hilbench("run", str(scenario), "--out", str(out))
    wait_for_steps(proc, out / "log.mcap", 200)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    pids = controller_pids(out / "log.mcap")
    assert pids, "the log names no controller"
    return pids


def _single_sender(log: Path) -> None:
    """Every frame the plant got came from one controller: one unbroken MAVLink sequence,
    and each sample answered once."""
    frames = [m.data for m in read_log(log, ["/link/mav0/to_plant"])]
    seqs = [f["seq"] for f in frames]
    assert seqs and all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:], strict=False)), seqs
    answers = [f["answers"] for f in frames if "answers" in f]
    assert len(answers) == len(set(answers))


def test_sigkill_of_the_run_leaves_no_controller(make_scenario, tmp_path):
    port = free_port()
    address = f'address = "udp:127.0.0.1:{port}"'
    killed = make_scenario(**{'clock = "lockstep"': 'clock = "realtime"',
                              'address = "udp:127.0.0.1:0"': address})
    pids = _kill_mid_run(killed, tmp_path / "killed")
    try:
        time.sleep(1.0)
        assert [pid for pid in pids if running(pid)] == []
        after = make_scenario(**{"duration = 60.0": "duration = 3.0",
                                 'address = "udp:127.0.0.1:0"': address})
        proc = hilbench("run", str(after), "--out", str(tmp_path / "after"))
        out, err = proc.communicate(timeout=120)
        result = json.loads((tmp_path / "after" / "result.json").read_text())
        assert result["commands"] == result["samples"] == 30, (out, err)
        _single_sender(tmp_path / "after" / "log.mcap")
    finally:
        kill_leftovers(pids)


def test_a_controller_behind_a_wrapper_sees_its_lifeline_cut(make_scenario, tmp_path):
    """PDEATHSIG reaches the wrapper only; the controller under it exits on the lifeline."""
    pidfile = tmp_path / "controller.pid"
    wrapper = (f'["sh", "-c", "{{python}} -m controllers.hovercraft --reference case1 '
               f'\\"$@\\" & echo $! > {pidfile}; wait", "sh"]')
    old = '["{python}", "-m", "controllers.hovercraft_nmpc", "--reference", "{reference}"]'
    scenario = make_scenario(**{'clock = "lockstep"': 'clock = "realtime"', old: wrapper})
    pids = _kill_mid_run(scenario, tmp_path / "wrapped")
    inner = int(pidfile.read_text())
    try:
        deadline = time.monotonic() + 1.0
        while running(inner) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not running(inner)
        assert [pid for pid in pids if running(pid)] == []
        log = (tmp_path / "wrapped" / "controller.log").read_text()
        assert "the testbench is gone" in log
    finally:
        kill_leftovers([*pids, inner])
