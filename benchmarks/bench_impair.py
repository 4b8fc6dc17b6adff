"""Impairment layer overhead per frame in lockstep: offer (fate draws), delay line, delivery,
against the same frames through an unimpaired layer, side by side in one run.

The inner transport is a no-op link, so the numbers are the layer's own cost; the log write
of each copy (the recorder) is measured separately, because a run pays it with or without
impairments.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from hil.impair import BurstLoss, Impairment, ImpairmentSpec, Jitter, link_rng
from hil.impaired_link import ImpairedLink
from hil.link import Frame, Link
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.plant_port import describe
from testbench.log.writer import RunLogWriter
from testbench.running.recorder import Recorder

TARGET_US = 20.0
FULL = ImpairmentSpec(delay=0.02, jitter=Jitter("normal", sigma=0.005), loss=0.05,
                      duplicate=0.02, corrupt=0.01, outages=((1.0, 1.5),), reorder=True)
BURST = ImpairmentSpec(delay=0.01, burst=BurstLoss(0.02, 0.25))


class _Null(Link):
    def send(self, frame: Frame) -> None:
        pass

    def _recv_internal(self, timeout):
        return None

    def _close(self) -> None:
        pass


def _frames(n: int) -> list[tuple[Frame, dict, float]]:
    codec = mc.MavlinkCodec(1, 1)
    out = []
    for k in range(n):
        msg = mc.odometry(k * 0.01, {"x": 0.1 * k, "y": 1.0, "psi": 0.3})
        out.append((codec.encode(msg), describe(msg), k * 0.01))
    return out


def _per_frame_us(spec: ImpairmentSpec, frames, observer) -> float:
    link = ImpairedLink(_Null(), Impairment(spec, link_rng(0, "b", "to_controller")),
                        Impairment(ImpairmentSpec(), link_rng(0, "b", "to_plant")), observer,
                        clock=lambda: 0.0)
    t0 = time.perf_counter()
    for frame, meta, t in frames:
        link.send(frame, meta, t)
        while (c := link.next_to_controller(t)) is not None:
            link.deliver_one(c)
    link.abandon()
    elapsed = time.perf_counter() - t0
    link.close()
    return elapsed / len(frames) * 1e6


def run(n_frames: int = 20000, repeats: int = 5) -> dict:
    frames = _frames(n_frames)
    res: dict[str, list[float]] = {"null": [], "full": [], "burst": [], "full_logged": []}
    with tempfile.TemporaryDirectory() as tmp:
        writer = RunLogWriter(Path(tmp) / "b.mcap", wall_t0=time.monotonic())
        rec = Recorder(writer, "b", time.monotonic())
        for _ in range(repeats):  # alternate, so machine load hits every variant alike
            res["null"].append(_per_frame_us(ImpairmentSpec(), frames, lambda d, c: None))
            res["full"].append(_per_frame_us(FULL, frames, lambda d, c: None))
            res["burst"].append(_per_frame_us(BURST, frames, lambda d, c: None))
            res["full_logged"].append(_per_frame_us(FULL, frames, rec.copy))
        writer.close()
    med = {k: float(np.median(v)) for k, v in res.items()}
    overhead = med["full"]
    return {"n_frames": n_frames, "repeats": repeats,
            "us_per_frame_median": med,
            "impairment_over_null_us": med["full"] - med["null"],
            "log_write_us": med["full_logged"] - med["full"],
            "targets": {"layer_us_per_frame": {"value": overhead, "target": TARGET_US,
                                               "met": overhead < TARGET_US}}}


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
