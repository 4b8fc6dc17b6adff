"""Instructions per sample of the hovercraft controller's pieces, for callgrind.

Why: on the shared machine `thread_time` of a 100 us piece drifts more than a change moves
it; instruction counts do not. Run under callgrind with collection off at start; this
switches it on around each phase (`callgrind_control`) and dumps it, one file per phase:

    valgrind --tool=callgrind --instr-atstart=no --callgrind-out-file=/tmp/cg.out \\
        .venv/bin/python -m benchmarks.callgrind_sample [sample|make_step] [N]
    grep ^totals /tmp/cg.out.*        # divide by N

`sample` (default): .1 the controller's whole sample over loopback UDP (the plant's
datagram sent, `next_sample`, `make_step`, `answer`, the answer drained); .2 the same
samples' solves replayed on their recorded inputs; .3 the driver's own send and drain.
Outside the solve = (.1 - .2 - .3) / N. `make_step`: .1 N steps, .2 their solves
replayed, .3 the reference rows alone; the set-up outside the solve = (.1 - .2) / N.
`arrival`: .1 only the path from the sample's arrival to its answer (`next_sample`,
`make_step`, `answer`; collection switched on and off around it each sample), the
controller's preparation (`HovercraftNMPC.prepare`, where the tree has it) run after each
answer with collection off, as the serve loop runs it in the idle time; .2 the N switches
alone (their subprocess calls' Python). `prepare`: .1 the preparations alone, the arrival
path off, .2 the switches. Per sample = (.1 - .2) / N. Run this file by path with another
tree on PYTHONPATH to count that tree (a tree without `prepare` runs none).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from controllers.common.references import parse_reference
from controllers.hovercraft.model import load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from controllers.hovercraft.ref_ahead import ReferenceAhead

BINDING = Path(__file__).resolve().parent.parent / "fmus" / "hovercraft" / "binding.toml"
STATE = ("x", "y", "psi", "u", "v", "r")


def _callgrind(*args: str) -> None:
    subprocess.run(["callgrind_control", *args, str(os.getpid())], capture_output=True,
                   check=False)


def _phase(name: str, body: Any) -> None:
    """`body()` with collection on, then its counts dumped as `name`."""
    _callgrind("-z")
    _callgrind("-i", "on")
    body()
    _callgrind("-i", "off")
    _callgrind(f"--dump={name}")


def _recording(nmpc: HovercraftNMPC, rec: list) -> None:
    """Keep each solve's inputs (one append a sample) for the replay."""
    orig = nmpc._solve_rti

    def solve(w: np.ndarray, g: np.ndarray, lbw: np.ndarray, ubw: np.ndarray) -> Any:
        rec.append((w, g, lbw.copy(), ubw.copy()))
        return orig(w, g, lbw, ubw)

    nmpc._solve_rti = solve  # type: ignore[method-assign]


def _replay(nmpc: HovercraftNMPC, rec: list) -> None:
    """The recorded solves with the timers `make_step` reads around them."""
    for w0, g, lb, ub in rec:
        t0, c0 = time.perf_counter(), time.thread_time()
        HovercraftNMPC._solve_rti(nmpc, w0, g, lb, ub)
        _ = (time.perf_counter() - t0, time.thread_time() - c0)


def make_step_phases(n: int) -> None:
    nmpc = HovercraftNMPC(NmpcSettings(), load_params(), parse_reference("case1"))
    rng = np.random.default_rng(1)
    xs = [np.array([0, 0, 0.78, 0.3, 0, 0.0]) + rng.normal(0, 0.01, 6) for _ in range(n + 40)]
    for k in range(40):
        nmpc.make_step(k * 100000 * 1e-6, xs[k])
    rec: list = []
    _recording(nmpc, rec)
    _phase("make_step", lambda: [nmpc.make_step(k * 100000 * 1e-6, xs[k])
                                 for k in range(40, 40 + n)])
    _phase("solve", lambda: _replay(nmpc, rec))
    rows = ReferenceAhead(nmpc.reference, nmpc._ref_offsets, 0.1)
    rows.rows(0.0)
    rows.rows(0.1)
    _phase("reference", lambda: [rows.rows(k * 100000 * 1e-6) for k in range(2, 2 + n)])


def _drain(plant: socket.socket) -> None:
    """Read what the controller sent the plant socket, without waiting."""
    while True:
        try:
            plant.recv(2048, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return


def sample_phases(n: int) -> None:
    from benchmarks.bench_sample_cpu import rig
    from hil.transports.mavlink import codec as mc

    plant, ep, nmpc, codec, to_ctrl, rng = rig(1)
    state = dict(x=0.0, y=0.0, psi=0.78, u=0.3, v=0.0, r=0.0)
    datas = []
    for k in range(2 * n + 60):
        for key in state:
            state[key] += float(rng.normal(0.0, 0.01))
        datas.append(codec.encode(mc.odometry(0.1 * k, state)).data)
    it = iter(datas)

    def one() -> None:
        plant.sendto(next(it), to_ctrl)
        time.sleep(0.0002)
        sample = ep.next_sample(1.0)
        u, info = nmpc.make_step(sample.t, np.array([sample.signals[s] for s in STATE]))
        ep.answer(sample, {"tau_u": float(u[0]), "tau_r": float(u[1])},
                  {"solve_ms": info["solve_ms"], "status": 0.0, "iters": float(info["iters"])})
        _drain(plant)

    def driver() -> None:
        for _ in range(n):
            plant.sendto(next(it), to_ctrl)
            time.sleep(0.0002)
            _drain(plant)

    try:
        for _ in range(40):
            one()
        rec: list = []
        _recording(nmpc, rec)
        _phase("sample", lambda: [one() for _ in range(n)])
        _phase("solve", lambda: _replay(nmpc, rec))
        _phase("driver", driver)
    finally:
        ep.link.close()
        plant.close()


def _switches(n: int) -> None:
    """n on/off switches alone, dumped as `switches` (to subtract their Python)."""
    for _ in range(n):
        _callgrind("-i", "on")
        _callgrind("-i", "off")
    _callgrind("--dump=switches")


def split_phases(n: int, count_prepare: bool) -> None:
    """The arrival path (or, `count_prepare`, the preparations) of n samples over loopback
    UDP, collection switched per sample (the module docstring's `arrival` / `prepare`)."""
    from benchmarks.bench_sample_cpu import rig
    from hil.transports.mavlink import codec as mc

    plant, ep, nmpc, codec, to_ctrl, rng = rig(1)
    prepare = getattr(nmpc, "prepare", None)
    state = dict(x=0.0, y=0.0, psi=0.78, u=0.3, v=0.0, r=0.0)
    datas = []
    for k in range(n + 40):
        for key in state:
            state[key] += float(rng.normal(0.0, 0.01))
        datas.append(codec.encode(mc.odometry(0.1 * k, state)).data)

    def switch(flag: bool, state: str) -> None:
        if flag:
            _callgrind("-i", state)

    def one(data: bytes, counted: bool) -> None:
        plant.sendto(data, to_ctrl)
        time.sleep(0.0002)
        arrival, prep = counted and not count_prepare, counted and count_prepare
        switch(arrival, "on")
        sample = ep.next_sample(1.0)
        u, info = nmpc.make_step(sample.t, np.array([sample.signals[s] for s in STATE]))
        ep.answer(sample, {"tau_u": float(u[0]), "tau_r": float(u[1])},
                  {"solve_ms": info["solve_ms"], "status": 0.0, "iters": float(info["iters"])})
        switch(arrival, "off")
        if prepare is not None:
            switch(prep, "on")
            prepare()
            switch(prep, "off")
        _drain(plant)

    try:
        for data in datas[:40]:
            one(data, False)
        _callgrind("-z")
        for data in datas[40:]:
            one(data, True)
        _callgrind("--dump=prepare" if count_prepare else "--dump=arrival")
        _switches(n)
    finally:
        ep.link.close()
        plant.close()


if __name__ == "__main__":
    mode = sys.argv[1] if len(sys.argv) > 1 else "sample"
    count = int(sys.argv[2]) if len(sys.argv) > 2 else 150
    if mode in ("arrival", "prepare"):
        split_phases(count, mode == "prepare")
    else:
        (make_step_phases if mode == "make_step" else sample_phases)(count)
