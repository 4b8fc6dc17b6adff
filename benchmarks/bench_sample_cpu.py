"""Per-sample CPU of the lockstep round trip's pieces, on the real endpoint over loopback UDP.

Why: on a shared 2-core machine the wall-clock overhead outside the solve is mostly the
scheduler's, so the code's own cost is measured here as CPU (`thread_time`) of each piece of
one sample: the controller's receive + decode, its NMPC set-up outside the solve, the solve
(`solve_cpu_ms`), its answer (three NAMED_VALUE_FLOAT and the command in one burst), then
its preparation of the next sample (`HovercraftNMPC.prepare`, after the answer, as the serve
loop runs it; 0 on a tree without it: not on the arrival -> answer path); the
plant's pack of ODOMETRY (its description without the fields), the fields read when the
copy is logged (after the datagram went out), its peek and delivery decode of the answer
frames. Not a
section of `python -m benchmarks` (run it on its own, alternating trees, to compare):

    python -m benchmarks.bench_sample_cpu [--samples 600]
    python -m benchmarks.bench_sample_cpu --timeline   # the round trip across two processes
    python -m benchmarks.bench_sample_cpu --run        # the plant's steps in a Case 1 run
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import time
from pathlib import Path

import numpy as np

from controllers.common.references import parse_reference
from controllers.hovercraft.model import load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from hil.link import Frame
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.endpoint import ControllerEndpoint
from hil.transports.mavlink.plant_port import _DEFAULT_ROLES, describe, describe_decoded

BINDING = Path(__file__).resolve().parent.parent / "fmus" / "hovercraft" / "binding.toml"
STATE = ("x", "y", "psi", "u", "v", "r")


def rig(seed: int) -> tuple:
    """A plant socket, the real controller endpoint bound to it over loopback UDP, the NMPC,
    the plant's codec, the endpoint's address and a seeded generator (this module's and
    `callgrind_sample`'s drivers)."""
    plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plant.bind(("127.0.0.1", 0))
    ep = ControllerEndpoint(f"udp:127.0.0.1:{plant.getsockname()[1]}", BINDING)
    ep._maybe_announce = lambda: None  # type: ignore[method-assign]  # no BOOT in the way
    nmpc = HovercraftNMPC(NmpcSettings(), load_params(), parse_reference("case1"))
    codec = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)
    to_ctrl = ep.link._sock.getsockname()  # type: ignore[attr-defined]
    return plant, ep, nmpc, codec, to_ctrl, np.random.default_rng(seed)


def run(n_samples: int = 600, seed: int = 1) -> dict:
    """Medians (us) of each piece over the samples after the first 50 (warm-up)."""
    plant, ep, nmpc, codec, to_ctrl, rng = rig(seed)
    prepare = getattr(nmpc, "prepare", None)
    state = dict(x=0.0, y=0.0, psi=0.78, u=0.3, v=0.0, r=0.0)
    pieces: dict[str, list[float]] = {k: [] for k in (
        "recv_decode", "setup", "solve", "answer", "prepare", "plant_pack",
        "plant_fields_logged",
        "plant_peek", "plant_redecode")}
    try:
        for k in range(n_samples):
            for key in state:
                state[key] += float(rng.normal(0.0, 0.01))
            c0 = time.thread_time()
            msg = mc.odometry(0.1 * k, state)
            frame = codec.encode(msg)
            meta = describe(msg, fields=False)  # as the port sends: fields when logged
            pieces["plant_pack"].append(time.thread_time() - c0)
            c0 = time.thread_time()
            mc.log_fields(meta["_msg"])
            pieces["plant_fields_logged"].append(time.thread_time() - c0)
            plant.sendto(frame.data, to_ctrl)
            time.sleep(0.0005)  # the datagram is there before the clock starts
            c0 = time.thread_time()
            sample = ep.next_sample(1.0)
            c1 = time.thread_time()
            u, info = nmpc.make_step(sample.t, np.array([sample.signals[s] for s in STATE]))
            telemetry = {"solve_ms": info["solve_ms"], "status": 0.0,
                         "iters": float(info["iters"])}
            c2 = time.thread_time()
            ep.answer(sample, {"tau_u": float(u[0]), "tau_r": float(u[1])}, telemetry)
            c3 = time.thread_time()
            if prepare is not None:
                prepare()
            pieces["prepare"].append(time.thread_time() - c3)
            solve = info["solve_cpu_ms"] * 1e-3
            pieces["recv_decode"].append(c1 - c0)
            pieces["setup"].append(c2 - c1 - solve)
            pieces["solve"].append(solve)
            pieces["answer"].append(c3 - c2)
            frames = [Frame(plant.recv(2048)) for _ in range(4 + (k % 10 == 0))]
            c0 = time.thread_time()
            for f in frames:  # as the port peeks (`MavlinkPlantPort.peek`)
                describe_decoded(codec.decode(f)[0], _DEFAULT_ROLES)
            c1 = time.thread_time()
            for f in frames:
                codec.decode(f)
            pieces["plant_peek"].append(c1 - c0)
            pieces["plant_redecode"].append(time.thread_time() - c1)
    finally:
        ep.link.close()
        plant.close()
    skip = min(50, n_samples // 2)
    return {"samples": n_samples, "unit": "us (thread_time, median)",
            **{k: round(1e6 * float(np.median(v[skip:])), 1) for k, v in pieces.items()}}


STAMPS = ("c_wake", "c_decoded", "c_solve_start", "c_solve_end", "c_sent")


def _controller_side(port: int, n_samples: int, conn) -> None:
    """The child: the real endpoint and NMPC, a CLOCK_MONOTONIC stamp (ns, the same clock in
    both processes) at each point of each sample, sent back at the end."""
    ep = ControllerEndpoint(f"udp:127.0.0.1:{port}", BINDING)
    ep._maybe_announce = lambda: None  # type: ignore[method-assign]
    nmpc = HovercraftNMPC(NmpcSettings(), load_params(), parse_reference("case1"))
    prepare = getattr(nmpc, "prepare", None)
    recv, now = ep.link.recv, time.monotonic_ns
    woke = [0]

    def stamped_recv(timeout):  # the sample's datagram is in the controller's hands
        frame = recv(timeout)
        if frame is not None and not woke[0]:
            woke[0] = now()
        return frame

    ep.link.recv = stamped_recv  # type: ignore[method-assign]
    conn.send(ep.link._sock.getsockname())  # type: ignore[attr-defined]
    rows = []
    for _ in range(n_samples):
        sample = ep.next_sample(5.0)
        decoded = now()
        u, info = nmpc.make_step(sample.t, np.array([sample.signals[s] for s in STATE]))
        solve_end = now()  # the set-up after the solve is a few us: counted with the answer
        solve_start = solve_end - round(info["solve_ms"] * 1e6)
        ep.answer(sample, {"tau_u": float(u[0]), "tau_r": float(u[1])},
                  {"solve_ms": info["solve_ms"], "status": 0.0, "iters": float(info["iters"])})
        rows.append((woke[0], decoded, solve_start, solve_end, now()))
        woke[0] = 0
        if prepare is not None:  # after the answer, as the serve loop does
            prepare()
    conn.send(rows)
    ep.link.close()


def timeline(n_samples: int = 600, plant_work_us: float = 1000.0, seed: int = 1) -> dict:
    """One sample's round trip end to end, controller in its own process: medians (us) of
    each gap between plant send, controller wake, decode done, set-up done (solve start),
    solve done, answer sent, plant wake, answer taken; `plant_work_us` of CPU spun by the
    plant between samples (its FMU steps and logging), so the controller sleeps as in a run."""
    import multiprocessing
    import select

    plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plant.bind(("127.0.0.1", 0))
    ctx = multiprocessing.get_context("fork")
    mine, theirs = ctx.Pipe()
    child = ctx.Process(target=_controller_side,
                        args=(plant.getsockname()[1], n_samples, theirs))
    child.start()
    to_ctrl = mine.recv()
    codec = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)
    rng = np.random.default_rng(seed)
    state = dict(x=0.0, y=0.0, psi=0.78, u=0.3, v=0.0, r=0.0)
    plant_rows = []
    now = time.monotonic_ns
    try:
        for k in range(n_samples):
            for key in state:
                state[key] += float(rng.normal(0.0, 0.01))
            spin_end = time.thread_time() + plant_work_us * 1e-6
            while time.thread_time() < spin_end:
                pass
            data = codec.encode(mc.odometry(0.1 * k, state)).data
            sent = now()
            plant.sendto(data, to_ctrl)
            select.select([plant], [], [], 5.0)
            wake = now()
            frames = [Frame(plant.recv(2048)) for _ in range(4 + (k % 10 == 0))]
            for f in frames:
                describe(codec.decode(f)[0])
            plant_rows.append((sent, wake, now()))
        ctrl_rows = mine.recv()
    finally:
        child.join(10)
        plant.close()
    skip = min(50, n_samples // 2)
    p, c = np.array(plant_rows[skip:], dtype=float), np.array(ctrl_rows[skip:], dtype=float)
    gaps = {"plant send -> controller wake": c[:, 0] - p[:, 0],
            "controller wake -> decoded": c[:, 1] - c[:, 0],
            "decoded -> solve start (set-up)": c[:, 2] - c[:, 1],
            "solve": c[:, 3] - c[:, 2],
            "solve end -> answer sent": c[:, 4] - c[:, 3],
            "answer sent -> plant wake": p[:, 1] - c[:, 4],
            "plant wake -> answer taken": p[:, 2] - p[:, 1],
            "round trip minus solve": (p[:, 2] - p[:, 0]) - (c[:, 3] - c[:, 2])}
    return {"samples": n_samples, "plant_work_us": plant_work_us,
            "unit": "us (CLOCK_MONOTONIC, median / p90)",
            **{k: [round(float(np.median(v)) / 1e3, 1),
                   round(float(np.percentile(v, 90)) / 1e3, 1)] for k, v in gaps.items()}}


RUN_STAMPS = ("sample stamped", "sample described", "sample's datagram sent",
              "sample's copy logged", "first answer frame read", "intake returned",
              "answer complete (peeked, accepted)", "delivery starts", "command applied")


def _stamping(orig: dict, cur: dict, rows: list) -> dict:
    """The wrappers `run_stamps` puts in place of the loop's and the link's methods: each
    calls the original and stamps one point of the sample's path (`RUN_STAMPS`)."""
    now = time.monotonic

    def sample(self, t, n):
        cur.clear()
        cur[0] = now()
        orig["_sample"](self, t, n)
        cur[1] = now()

    def deliver_one(self, copy):
        if not copy.meta.get("is_sample"):
            return orig["deliver_one"](self, copy)
        observer = self.observer

        def observe(direction, c):
            cur[2] = now()
            observer(direction, c)
        self.observer = observe
        try:
            orig["deliver_one"](self, copy)
        finally:
            self.observer = observer
        cur[3] = now()

    def intake(self, timeout):
        got = orig["intake"](self, timeout)
        if got and 3 in cur and 4 not in cur:
            cur[4], cur[5] = got[0][1], now()
        return got

    def await_answer(self, sample, base_t):
        orig["_await_answer"](self, sample, base_t)
        cur[6] = now()

    def deliver(self, t, handle):
        cur.setdefault(7, now())
        return orig["deliver"](self, t, handle)

    def apply(self, t, cmd):
        cur[8] = now()
        orig["_apply"](self, t, cmd)
        if len(cur) == len(RUN_STAMPS):
            rows.append([cur[i] for i in range(len(RUN_STAMPS))])
        cur.clear()

    return {"_sample": sample, "_await_answer": await_answer, "_apply": apply,
            "deliver_one": deliver_one, "intake": intake, "deliver": deliver}


def run_stamps(scenario: Path | None = None) -> dict:
    """Where the log's latency goes in a real lockstep run (Case 1 by default, in process,
    the controller its own process): the plant loop's own steps stamped (CLOCK_MONOTONIC)
    from the sample's latency stamp (`pending`, before `send_sample`) to the command's
    (`_apply`), by wrapping the loop's and the link's methods for this run only. Between the
    copy logged and the first answer frame read is the controller (wake, decode, set-up,
    solve, answer); everything else is the plant's, on the path. Medians / p90, us."""
    import contextlib
    import sys
    import tempfile

    from benchmarks.bench_loop import SCENARIOS, controller_overhead_ms
    from hil.impaired_link import ImpairedLink
    from hil.transports.mavlink.plant_port import MavlinkPlantPort
    from testbench.running import loop as lp
    from testbench.running.run import run_scenario
    from testbench.scenario.schema import load_scenario

    cur: dict[int, float] = {}
    rows: list[list[float]] = []
    saved = {(cls, name): getattr(cls, name) for cls, name in (
        (lp.PlantLoop, "_sample"), (lp.PlantLoop, "_await_answer"), (lp.PlantLoop, "_apply"),
        (ImpairedLink, "deliver_one"), (ImpairedLink, "intake"),
        (MavlinkPlantPort, "deliver"))}
    wrapped = _stamping({name: fn for (_, name), fn in saved.items()}, cur, rows)
    for cls, name in saved:
        setattr(cls, name, wrapped[name])
    try:
        with tempfile.TemporaryDirectory(prefix="hilbench-stamps-") as tmp, \
                contextlib.redirect_stdout(sys.stderr):
            path = scenario or SCENARIOS["case1"]
            result = run_scenario(load_scenario(path), Path(tmp) / "run",
                                  say=lambda *a: None).result
            over = controller_overhead_ms(Path(result["log"]))
    finally:
        for (cls, name), fn in saved.items():
            setattr(cls, name, fn)
    a = 1e6 * np.diff(np.array(rows[20:]), axis=1)
    gaps = {f"{RUN_STAMPS[i]} -> {RUN_STAMPS[i + 1]}":
            [round(float(np.median(a[:, i])), 1), round(float(np.percentile(a[:, i], 90)), 1)]
            for i in range(a.shape[1])}
    return {"samples": len(rows), "unit": "us (CLOCK_MONOTONIC, median / p90)",
            "controller_overhead_ms": over, "loadavg_1min": os.getloadavg()[0], **gaps}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(prog="benchmarks.bench_sample_cpu", description=__doc__)
    ap.add_argument("--samples", type=int, default=600)
    ap.add_argument("--timeline", action="store_true",
                    help="the round trip's timeline across two processes instead")
    ap.add_argument("--plant-work-us", type=float, default=1000.0)
    ap.add_argument("--run", action="store_true",
                    help="the plant's steps of a real Case 1 run's latency instead")
    a = ap.parse_args()
    if a.run:
        print(json.dumps(run_stamps()))
    else:
        print(json.dumps(timeline(a.samples, a.plant_work_us) if a.timeline
                         else run(a.samples)))
