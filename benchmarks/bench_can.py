"""CAN round trip between two OS processes over python-can's udp_multicast, and codec cost.

Why: on the ROV's CAN protocol every thruster command is answered by its node's status
frame, so command -> status is the shortest exchange the bench does over CAN and a floor
under what a CAN sample costs in wall time. Both sides run the product's code: this process
is the controller (``hil.transports.can.session.SessionProtocol.command_frames`` -> THR1_CMD with a
set-point and the counter, over ``hil.transports.can.link.CanLink`` on a ``CanAddress.fresh()``
address); the child is the plant-side thruster node 1
(``hil.transports.can.thruster_nodes.ThrusterBank``
fed by the DBC decode, answering with ``status_frame`` THR1_STATUS whose Counter echoes the
command's). One command is in flight at a time; a round trip is send of THR1_CMD -> receipt
of the THR1_STATUS carrying the same counter.

The child: ``python -m benchmarks.bench_can --node --link ADDRESS --binding FILE``. It
announces itself with PLANT_HEARTBEAT ACTIVE, stops on CTRL_HEARTBEAT STOPPING, on end of
its stdin or after ``--idle-timeout`` s without a frame, and prints its link's stats as one
JSON line on stdout when it ends.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from benchmarks.peer import await_hello
from hil.transports.can.codec import COUNTER_MODULO, CanCodec
from hil.transports.can.link import CanAddress, CanLink, frame_bits
from hil.transports.can.session import (
    CTRL_STOPPING,
    PLANT_ACTIVE,
    SessionProtocol,
    load_session_binding,
)
from hil.transports.can.thruster_nodes import NodeSettings, ThrusterBank

REPO = Path(__file__).resolve().parent.parent
BINDING = REPO / "fmus" / "rov" / "binding.toml"
ACTUATOR = "thrust_1"  # THR1_CMD -> THR1_STATUS
SETPOINT_AMPLITUDE = 400.0  # N, inside the binding's +-650 N limits
HELLO_PERIOD_S = 0.25  # the child repeats its heartbeat until the first command arrives


def _pcts_ms(s: np.ndarray) -> dict[str, float]:
    ms = s * 1e3
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()), "mean_ms": float(ms.mean())}


def _setpoint(k: int) -> float:
    """A set-point that changes every command, on the DBC's 0.02 N grid."""
    return round(SETPOINT_AMPLITUDE * math.sin(0.01 * k) / 0.02) * 0.02


def _status_values(k: int) -> dict[str, float]:
    thrust = _setpoint(k)
    s = NodeSettings()
    return {"Thrust": thrust, "Rpm": s.rpm(thrust), "Current": s.current(thrust),
            "Temperature": 25.0, "Counter": float(k % COUNTER_MODULO)}


def codec_cost(n: int = 5000, binding: Path = BINDING) -> dict:
    """In-process encode and decode cost per frame (us) of THR1_CMD and THR1_STATUS."""
    if n <= 0:
        raise ValueError("n must be positive")
    proto = SessionProtocol(load_session_binding(binding))
    sig = proto.session.can.actuators[ACTUATOR]
    rx = CanCodec(proto.session.can.dbc)
    out: dict = {}
    for name, make in (
        (sig.message, lambda k: proto.command_frames(k % COUNTER_MODULO,
                                                     {ACTUATOR: _setpoint(k)})[0]),
        (sig.status, lambda k: proto.status_frame(sig.status, _status_values(k))),
    ):
        t0 = time.perf_counter()
        frames = [make(k) for k in range(n)]
        enc_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        decoded = sum(rx.decode(f) is not None for f in frames)
        dec_s = time.perf_counter() - t0
        if decoded != n:
            raise RuntimeError(f"{name}: decoded {decoded} of {n} frames")
        enc_us, dec_us = enc_s / n * 1e6, dec_s / n * 1e6
        out[name] = {"bytes": len(frames[0].data), "encode_us": enc_us, "decode_us": dec_us,
                     "encode_decode_us": enc_us + dec_us}
    out["n"] = n
    return out


def _start_node(address: CanAddress, binding: Path) -> subprocess.Popen:
    argv = [sys.executable, "-m", "benchmarks.bench_can", "--node",
            "--link", str(address), "--binding", str(binding)]
    return subprocess.Popen(argv, cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)


def _plant_active(proto: SessionProtocol, frame) -> bool:
    d = proto.decode(frame)
    return d is not None and proto.heartbeat_state(d, "plant") == PLANT_ACTIVE


def _stop(child: subprocess.Popen, timeout: float = 5.0) -> dict | None:
    """Wait for the child to end (it was told to stop), then close its stdin (the fallback)
    and collect its stats line; kill it if it still does not end."""
    try:
        child.wait(timeout=timeout)  # its one stats line fits the pipe: no deadlock
    except subprocess.TimeoutExpired:
        pass
    try:
        out, _ = child.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        child.kill()
        child.communicate()
        return None
    lines = [ln for ln in (out or "").splitlines() if ln.startswith("{")]
    return json.loads(lines[-1]) if lines else None


def round_trips(n: int = 2000, warmup: int = 50, timeout: float = 2.0,
                binding: Path = BINDING, startup_timeout: float = 60.0) -> dict:
    """Send THR1_CMD, wait for the THR1_STATUS echoing its counter; `n` timed round trips.
    A node that does not come up, or a round trip without an answer within `timeout` s, is a
    RuntimeError; the child is killed on any way out."""
    if n <= 0:
        raise ValueError("n must be positive")
    proto = SessionProtocol(load_session_binding(binding))
    b = proto.session.can
    status_msg = b.actuators[ACTUATOR].status
    address = CanAddress.fresh()
    rtt = np.zeros(n)
    other_frames = thrust_mismatch = 0
    child_stats: dict | None = None
    with CanLink(address, expected=proto.codec.frame_lengths(), bitrate=b.bitrate,
                 record=False) as link:
        child = _start_node(address, binding)
        try:
            await_hello(link, child, lambda f: _plant_active(proto, f), "thruster node",
                        "PLANT_HEARTBEAT", timeout=startup_timeout)
            t_first = time.monotonic()
            frames_before, bits_before = link.load.frames, link.load.bits
            for k in range(warmup + n):
                if k == warmup:
                    t_first = time.monotonic()
                    frames_before, bits_before = link.load.frames, link.load.bits
                counter = k % COUNTER_MODULO
                setpoint = _setpoint(k)
                (frame,) = proto.command_frames(counter, {ACTUATOR: setpoint})
                sent = time.perf_counter()
                link.send(frame)
                got = None
                deadline = time.monotonic() + timeout
                while got is None:
                    reply = link.recv(max(0.0, deadline - time.monotonic()))
                    if reply is None:
                        raise RuntimeError(f"no {status_msg} for command {k} within {timeout} s")
                    d = proto.decode(reply)
                    if d is not None and d.message == status_msg \
                            and proto.counter_of(d) == counter:
                        got = time.perf_counter()
                        thrust_mismatch += abs(d.signals["Thrust"] - setpoint) > 0.011
                    else:
                        other_frames += 1
                if k >= warmup:
                    rtt[k - warmup] = got - sent
            span = time.monotonic() - t_first
            frames_rt, bits_rt = link.load.frames - frames_before, link.load.bits - bits_before
            link.send(proto.heartbeat_frame("controller", CTRL_STOPPING, 0, 0.0))
            child_stats = _stop(child)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        stats = link.stats()
    wire_bits = 2 * frame_bits(8)  # worst-case stuffing, command + status
    return {
        "n": n, "warmup": warmup, "address": str(address), **_pcts_ms(rtt),
        "other_frames": other_frames, "thrust_mismatch": int(thrust_mismatch),
        "wire_time_ms": wire_bits / b.bitrate * 1e3,
        "bus_load": {
            **stats["bus_load"], "sent": stats["sent"], "received": stats["received"],
            "rejected": stats["rejected"],
            "timed_frames": frames_rt, "timed_bits": bits_rt, "timed_s": span,
            "timed_mean_load": bits_rt / (b.bitrate * span) if span > 0 else 0.0,
            "bits_per_round_trip": bits_rt / n,
        },
        "child": child_stats, "child_exit": child.returncode,
    }


def run(n_round_trips: int = 2000, n_codec: int = 5000) -> dict:
    """CAN round trip between two processes over udp_multicast, and in-process codec cost."""
    return {"rtt": round_trips(n_round_trips), "codec": codec_cost(n_codec)}


def _node_main(argv: list[str]) -> int:
    """The child: thruster node(s) answering each THRn_CMD with THRn_STATUS."""
    ap = argparse.ArgumentParser(prog="benchmarks.bench_can")
    ap.add_argument("--node", action="store_true", required=True)
    ap.add_argument("--link", required=True, help="can:udp_multicast:GROUP:PORT")
    ap.add_argument("--binding", required=True)
    ap.add_argument("--idle-timeout", type=float, default=30.0)
    args = ap.parse_args(argv)
    proto = SessionProtocol(load_session_binding(args.binding))
    b = proto.session.can
    acts = list(b.actuators.values())
    bank = ThrusterBank([(s.name, s.message, s.status or "") for s in acts],
                        NodeSettings(status_hz=0.0))  # answers only, no own status rate
    stdin_closed = threading.Event()

    def watch_stdin() -> None:
        for _ in sys.stdin:
            pass
        stdin_closed.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    t0 = time.monotonic()
    answered = 0
    stopped_by = "stdin"
    with CanLink(args.link, expected=proto.codec.frame_lengths(), bitrate=b.bitrate,
                 record=False) as link:
        link.send(proto.heartbeat_frame("plant", PLANT_ACTIVE, 0, 0.0))  # up: announce it
        last_frame = time.monotonic()
        next_hello = last_frame + HELLO_PERIOD_S
        while not stdin_closed.is_set():
            now = time.monotonic()
            if answered == 0 and now >= next_hello:
                link.send(proto.heartbeat_frame("plant", PLANT_ACTIVE, 0, now - t0))
                next_hello = now + HELLO_PERIOD_S
            if now - last_frame > args.idle_timeout:
                stopped_by = "idle_timeout"
                break
            frame = link.recv(0.1)
            if frame is None:
                continue
            last_frame = time.monotonic()
            d = proto.decode(frame)
            if d is None:
                continue
            if proto.heartbeat_state(d, "controller") == CTRL_STOPPING:
                stopped_by = "stopping"
                break
            node = bank.by_command.get(d.message)
            if node is None:
                continue
            t = last_frame - t0
            enable = True if b.command_enable is None else d.signals[b.command_enable] >= 0.5
            sig = b.actuators[node.name]
            if not node.command(t, d.signals[sig.signal], enable,
                                proto.counter_of(d) or 0):
                continue
            values = node.status(t, node.output(t))
            if values is not None and node.status_message:
                link.send(proto.status_frame(node.status_message, values))
                answered += 1
        stats = link.stats()
    print(json.dumps({"answered": answered, "stopped_by": stopped_by, **stats}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(_node_main(sys.argv[1:]))
