"""A lockstep plant that dies while it holds records (Recorder.defer) loses only a tail of
each topic, never a record in the middle: the recovered log reads, every topic's sequence
numbers run from 0 without a gap, and the states are the steps from t = 0 in order. With
the controller paused nothing drains the queue in answer waits, so the crash finds it full:
the tail lost is still one cut through all topics, no more than the held records and the
open chunk (sequence numbers are given as records are written: only content shows a record
a broken deferral dropped)."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from testbench.log.reader import raw_batches, read_log, scan_log
from testbench.running.recorder import HELD_MAX
from tests.supervised.test_crash import controller_pid, finished, hilbench, kill_all

STEP = 0.005  # the hovercraft binding's plant step
FLUSH_S = 0.02  # the crash scenarios' log.flush_period_s
PAUSED = """
[[controller_faults]]
kind = "pause"
t = 1.0
duration = 20.0

[failsafe]
timeout = 0.3
action = "hold"
"""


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


def test_a_crash_while_the_queue_is_full_loses_one_tail_through_all_topics(crash_scenario,
                                                                           tmp_path: Path):
    out = tmp_path / "run"
    proc = hilbench("run", str(crash_scenario("segv", crash_at=3.42, extra=PAUSED)),
                    "--out", str(out))
    finished(proc)
    result = json.loads((out / "result.json").read_text())
    try:
        assert result["verdict"] == "error" and result["supervisor"]["log_recovery"]["recovered"]
        log = out / "log.mcap"
        steps = [m.data["k"] for m in read_log(log, ["/timing/step"])]
        assert steps == list(range(len(steps)))  # contiguous: none dropped mid-topic
        states = [m.data["t"] for m in read_log(log, ["/plant/state"])]
        assert all(abs(t - k * STEP) < 1e-9 for k, t in enumerate(states))
        assert len(states) - 2 <= len(steps) < len(states)
        views = [m.data["t"] for m in read_log(log, ["/foxglove/signals"])]
        assert views == sorted(views) and len(views) > 10
        # one cut: the per-step topics and the views end within a sample of each other
        ends = [states[-1], steps[-1] * STEP, views[-1]]
        assert max(ends) - min(ends) <= 0.1 + 1e-9, ends
        # the paused stretch (from 1.0 s): records per step and per wall second, as made
        assert steps[-1] * STEP > 1.0  # the log reaches into the pause
        made = [m for m in read_log(log) if m.log_time_s >= 1.0 and isinstance(m.data, dict)
                and "wall_s" in m.data]
        per_step = len(made) / sum(1 for m in made if m.topic == "/timing/step")
        walls = [m.data["wall_s"] for m in made]
        per_flush = len(made) / (max(walls) - min(walls)) * FLUSH_S
        # the open chunk: what one flush period made, or on a loaded machine, where the
        # flush thread runs late, as many as the largest chunk this run's flushes wrote
        open_chunk = max(per_flush, max(len(b.log_ns) for b in raw_batches(log)))
        lost_steps = result["steps"] - len(steps)
        assert lost_steps > 0
        assert lost_steps * per_step <= HELD_MAX + open_chunk, (lost_steps, per_step,
                                                                 open_chunk)
    finally:
        kill_all([controller_pid(result)])
