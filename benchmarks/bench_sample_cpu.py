"""Per-sample CPU of the lockstep round trip's pieces, on the real endpoint over loopback UDP.

Why: on a shared 2-core machine the wall-clock overhead outside the solve is mostly the
scheduler's, so the code's own cost is measured here as CPU (`thread_time`) of each piece of
one sample: the controller's receive + decode, its NMPC set-up outside the solve, the solve
(`solve_cpu_ms`), its answer (three NAMED_VALUE_FLOAT and the command in one burst); the
plant's pack of ODOMETRY and its peek and delivery decode of the answer frames. Not a
section of `python -m benchmarks` (run it on its own, alternating trees, to compare):

    python -m benchmarks.bench_sample_cpu [--samples 600]
"""

from __future__ import annotations

import argparse
import json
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
from hil.transports.mavlink.plant_port import describe

BINDING = Path(__file__).resolve().parent.parent / "fmus" / "hovercraft" / "binding.toml"
STATE = ("x", "y", "psi", "u", "v", "r")


def run(n_samples: int = 600, seed: int = 1) -> dict:
    """Medians (us) of each piece over the samples after the first 50 (warm-up)."""
    plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plant.bind(("127.0.0.1", 0))
    ep = ControllerEndpoint(f"udp:127.0.0.1:{plant.getsockname()[1]}", BINDING)
    ep._maybe_announce = lambda: None  # type: ignore[method-assign]  # no BOOT in the way
    nmpc = HovercraftNMPC(NmpcSettings(), load_params(), parse_reference("case1"))
    codec = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)
    to_ctrl = ep.link._sock.getsockname()  # type: ignore[attr-defined]
    rng = np.random.default_rng(seed)
    state = dict(x=0.0, y=0.0, psi=0.78, u=0.3, v=0.0, r=0.0)
    pieces: dict[str, list[float]] = {k: [] for k in (
        "recv_decode", "setup", "solve", "answer", "plant_pack", "plant_peek",
        "plant_redecode")}
    try:
        for k in range(n_samples):
            for key in state:
                state[key] += float(rng.normal(0.0, 0.01))
            c0 = time.thread_time()
            msg = mc.odometry(0.1 * k, state)
            frame = codec.encode(msg)
            describe(msg)
            pieces["plant_pack"].append(time.thread_time() - c0)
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
            solve = info["solve_cpu_ms"] * 1e-3
            pieces["recv_decode"].append(c1 - c0)
            pieces["setup"].append(c2 - c1 - solve)
            pieces["solve"].append(solve)
            pieces["answer"].append(c3 - c2)
            frames = [Frame(plant.recv(2048)) for _ in range(4 + (k % 10 == 0))]
            c0 = time.thread_time()
            for f in frames:
                describe(codec.decode(f)[0])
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


if __name__ == "__main__":
    ap = argparse.ArgumentParser(prog="benchmarks.bench_sample_cpu", description=__doc__)
    ap.add_argument("--samples", type=int, default=600)
    print(json.dumps(run(ap.parse_args().samples)))
