"""A lockstep plant that dies while it holds records (Recorder.defer) loses only a tail of
each topic, never a record in the middle: the recovered log reads, every topic's sequence
numbers run from 0 without a gap, and the states are the steps from t = 0 in order."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from testbench.log.reader import read_log, scan_log
from tests.supervised.test_crash import controller_pid, finished, hilbench, kill_all

STEP = 0.005  # the hovercraft binding's plant step


def test_a_killed_lockstep_run_loses_a_tail_of_each_topic_and_no_more(crash_scenario,
                                                                       tmp_path: Path):
    out = tmp_path / "run"
    proc = hilbench("run", str(crash_scenario("segv", crash_at=3.42)), "--out", str(out))
    finished(proc)
    result = json.loads((out / "result.json").read_text())
    try:
        assert result["verdict"] == "error" and result["supervisor"]["log_recovery"]["recovered"]
        log = out / "log.mcap"
        assert scan_log(log).closed and not scan_log(log).skipped
        seqs: dict[str, list[int]] = {}
        with open(log, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
                seqs.setdefault(channel.topic, []).append(message.sequence)
        for topic, got in seqs.items():
            assert got == list(range(len(got))), topic
        states = [m.data["t"] for m in read_log(log, ["/plant/state"])]
        assert len(states) > 100
        assert all(abs(t - k * STEP) < 1e-9 for k, t in enumerate(states))
        steps = [m.data["k"] for m in read_log(log, ["/timing/step"])]
        # a state (t_k+1) goes before its step's timing (k): the tail is cut in that order
        assert steps == list(range(len(steps))) and len(states) - 2 <= len(steps) < len(states)
    finally:
        kill_all([controller_pid(result)])
