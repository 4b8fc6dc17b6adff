"""Where the time of a whole `hilbench run` goes outside its loop: a timeline from process
start to exit, without strace (which inflates every system call it sees).

    python -m benchmarks.run_timeline [SCENARIO] [--pairs N --other TREE]

One run is `python -m testbench.cli run SCENARIO --out DIR` as `bench_loop.whole_run_s`
starts it, through a two-line wrapper that notes the wall time of the first fork (the plant
worker: `os.register_at_fork`; the controller is spawned by `_posixsubprocess`, which runs no
fork hooks). Every other mark is read from what the run leaves behind:

- the controller spawned: `controller.log`'s change time (opened just before the spawn);
- worker ready: the log's `controller_started` event (the controller released from its gate,
  the FMU next; then the handshake waits for the controller's first BOOT);
- loop start: the first `/plant/state` message (the handshake is over: both are ready);
- loop end: loop start + result.json `wall_s`; the log closed: `log.mcap`'s change time;
- result.json written: its change time; the CLI's `main` done (the worker reaped, the
  summary printed): noted by the wrapper as `main` returns or calls `os._exit`; exit: the
  process's end (interpreter finalisation, if any).

With `--other TREE` the runs alternate between this tree and TREE (PYTHONPATH and cwd TREE),
N pairs, and the medians of both are printed side by side.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = "scenarios/hovercraft_case1.toml"
WRAPPER = ("import os, runpy, sys, time\n"
           "marks, me, real_exit = [], os.getpid(), os._exit\n"
           "os.register_at_fork(before=lambda: marks.append(time.time()) if not marks else None)\n"
           "fork_file = sys.argv.pop()\n"
           "sys.argv[0] = 'hilbench'\n"
           "def note():\n"
           "    if os.getpid() == me:  # not the forked worker's own exit\n"
           "        with open(fork_file, 'w') as f:\n"
           "            f.write(repr([marks[0], time.time()]))\n"
           "def noted_exit(code):  # `hilbench run` may end with os._exit\n"
           "    note()\n"
           "    real_exit(code)\n"
           "os._exit = noted_exit\n"
           "try:\n"
           "    runpy.run_module('testbench.cli', run_name='__main__')\n"
           "finally:\n"
           "    note()\n")
PHASES = ("parent_pre_fork", "worker_to_controller_spawn", "worker_setup",
          "wait_for_controller", "loop", "log_close", "metrics_result_json",
          "worker_exit_parent_summary", "parent_finalisation")


def _log_marks(log: Path) -> tuple[float, float]:
    """(the controller released, the first plant state): wall times from the log."""
    released = first_state = 0.0
    with log.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.topic == "/events" and not released and \
                    b'"controller_started"' in message.data:
                released = message.publish_time * 1e-9
            elif channel.topic == "/plant/state" and not first_state:
                first_state = message.publish_time * 1e-9
            if released and first_state:
                break
    return released, first_state


def one_run(tree: Path, scenario: str, out: Path) -> dict[str, float]:
    """One whole run of `tree`: each phase's seconds and the total."""
    fork_file = out.with_suffix(".fork")
    env = {**os.environ, "PYTHONPATH": str(tree)}
    t0 = time.time()
    proc = subprocess.run([sys.executable, "-c", WRAPPER, "run", scenario, "--out", str(out),
                           str(fork_file)], capture_output=True, text=True, cwd=tree, env=env)
    t_end = time.time()
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"run failed ({proc.returncode}): {proc.stderr[-2000:]}")
    fork, returned = json.loads(fork_file.read_text())
    result = json.loads((out / "result.json").read_text())
    released, first_state = _log_marks(out / "log.mcap")
    spawned = (out / "controller.log").stat().st_ctime
    loop_end = first_state + result["wall_s"]
    marks = [t0, fork, spawned, released, first_state, loop_end,
             (out / "log.mcap").stat().st_mtime, (out / "result.json").stat().st_mtime,
             returned, t_end]
    row = {name: b - a for name, a, b in zip(PHASES, marks[:-1], marks[1:], strict=True)}
    row["total"] = t_end - t0
    row["outside_loop"] = row["total"] - row["loop"]
    return row


def _medians(rows: list[dict[str, float]]) -> dict[str, float]:
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", nargs="?", default=SCENARIO)
    ap.add_argument("--pairs", type=int, default=1)
    ap.add_argument("--other", type=Path, help="a second tree, alternated with this one")
    args = ap.parse_args(argv)
    trees = [ROOT] + ([args.other.resolve()] if args.other else [])
    rows: dict[Path, list[dict[str, float]]] = {t: [] for t in trees}
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="hilbench-timeline-") as tmp:
        for i in range(args.pairs):
            for order, tree in enumerate(trees if i % 2 == 0 else trees[::-1]):
                rows[tree].append(one_run(tree, args.scenario, Path(tmp) / f"r{i}-{order}"))
    out = {"load_before": load0, "load_after": os.getloadavg()[0], "pairs": args.pairs,
           "medians_s": {str(t): _medians(r) for t, r in rows.items()},
           "totals_s": {str(t): [round(x["total"], 3) for x in r] for t, r in rows.items()}}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
