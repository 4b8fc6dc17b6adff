"""MAVLink round trip between two OS processes over loopback UDP, and raw codec cost.

Why: in lockstep every controller sample waits one round trip, so this is a floor under the
wall time per sample. The parent plays the plant (``hil.transports.mavlink.codec.odometry`` +
``MavlinkCodec.encode`` over ``hil.link.UdpLink``); the child is the product's own
``hil.transports.mavlink.endpoint.ControllerEndpoint`` with a step function that does nothing, so
what is
measured is hil's link, codec and endpoint, not a controller. One sample is in flight at a
time; the round trip is send of ODOMETRY -> receipt of the HIL_ACTUATOR_CONTROLS that carries
its ``time_usec``.

The same round trip over a serial line (``serial_round_trips``): two pseudo-terminals joined
as a null modem (``tests/transports/mavlink/null_modem.py``) at 921600 baud; a pty carries
bytes at once, so beside the measured round trip the report gives the time the same bytes
would take on a real line (10 bits per byte). And the cost of MAVLink 2 signing per frame
(``signing_cost``): packing signed minus packing unsigned, and checking a signature.

The child: ``python -m benchmarks.bench_mavlink --echo --link ADDRESS --binding FILE``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from benchmarks.peer import await_hello
from hil.link import Link
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.links import BITS_PER_BYTE, Address, listen
from hil.transports.mavlink.udp import UdpLink

REPO = Path(__file__).resolve().parent.parent
BINDING = REPO / "fmus" / "hovercraft" / "binding.toml"
PERIOD_S = 0.1  # sample times advance as in the scenarios (heartbeats at 1 Hz of sample time)
STATE = {"x": 1.25, "y": -0.5, "psi": 0.3, "u": 0.7, "v": -0.05, "r": 0.02}


def _pcts_ms(s: np.ndarray) -> dict[str, float]:
    ms = s * 1e3
    return {"p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()), "mean_ms": float(ms.mean())}


def codec_cost(n: int = 20000) -> dict:
    """In-process pack and parse cost per message (us), for both messages of a sample."""
    plant = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)
    ctrl = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.CONTROLLER_COMPONENT)
    controls = [0.3, -0.2]
    out = {}
    for name, make, enc, dec in (
        ("odometry", lambda k: mc.odometry(k * PERIOD_S, STATE), plant, ctrl),
        ("hil_actuator_controls", lambda k: mc.actuator_controls(k * PERIOD_S, controls),
         ctrl, plant),
    ):
        frames = []
        t0 = time.perf_counter()
        for k in range(n):
            frames.append(enc.encode(make(k)))
        pack_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        parsed = 0
        for f in frames:
            parsed += len(dec.decode(f))
        parse_s = time.perf_counter() - t0
        if parsed != n:
            raise RuntimeError(f"{name}: parsed {parsed} of {n} messages")
        out[name] = {"bytes": len(frames[0].data), "pack_us": pack_s / n * 1e6,
                     "parse_us": parse_s / n * 1e6}
    out["n"] = n
    return out


def _start_echo(address: str, binding: Path) -> subprocess.Popen:
    argv = [sys.executable, "-m", "benchmarks.bench_mavlink", "--echo",
            "--link", address, "--binding", str(binding)]
    return subprocess.Popen(argv, cwd=REPO, stdin=subprocess.DEVNULL)


def round_trips(n: int = 2000, warmup: int = 50, timeout: float = 2.0) -> dict:
    """Send ODOMETRY, wait for the matching command; wall time of each of `n` round trips."""
    with UdpLink.listen(Address.parse("udp:127.0.0.1:0")) as link:
        return _round_trips(link, str(link.local_address), n, warmup, timeout)


def serial_round_trips(n: int = 2000, warmup: int = 50, baud: int = 921600,
                       timeout: float = 2.0) -> dict:
    """The round trip over two pseudo-terminals joined as a null modem, beside the time its
    bytes (ODOMETRY out, HIL_ACTUATOR_CONTROLS back) would take on a line at `baud`."""
    from tests.transports.mavlink.null_modem import NullModem

    with NullModem() as nm:
        link = listen(Address.parse(f"serial:{nm.a}:{baud}"))
        with link:
            res = _round_trips(link, f"serial:{nm.b}:{baud}", n, warmup, timeout)
    codec = mc.MavlinkCodec(1, 1)
    out_b = len(codec.encode(mc.odometry(1.0, STATE)).data)
    back_b = len(codec.encode(mc.actuator_controls(1.0, [0.0, 0.0])).data)
    wire_ms = (out_b + back_b) * BITS_PER_BYTE / baud * 1e3
    return {**res, "baud": baud, "bytes_out": out_b, "bytes_back": back_b,
            "wire_ms": wire_ms, "p50_plus_wire_ms": res["p50_ms"] + wire_ms}


def signing_cost(n: int = 20000) -> dict:
    """MAVLink 2 signing per frame, in process: packing an ODOMETRY signed minus unsigned
    (the SHA-256 and 13 bytes), and checking one signature (`signing.Verifier`)."""
    from hil.transports.mavlink.signing import Verifier

    key = bytes(range(32))
    plain, signed = mc.MavlinkCodec(1, 1), mc.MavlinkCodec(1, 1, key)
    out: dict = {"n": n}
    for name, codec in (("plain", plain), ("signed", signed)):
        t0 = time.perf_counter()
        frames = [codec.encode(mc.odometry(k * PERIOD_S, STATE)) for k in range(n)]
        out[f"pack_{name}_us"] = (time.perf_counter() - t0) / n * 1e6
        if name == "signed":
            v = Verifier(key)
            t0 = time.perf_counter()
            bad = sum(v.check(f.data) is not None for f in frames)
            out["verify_us"] = (time.perf_counter() - t0) / n * 1e6
            if bad:
                raise RuntimeError(f"{bad} of {n} signed frames failed to verify")
    out["sign_us"] = out["pack_signed_us"] - out["pack_plain_us"]
    out["sign_plus_verify_us"] = out["sign_us"] + out["verify_us"]
    return out


def _round_trips(link: Link, child_link: str, n: int, warmup: int, timeout: float) -> dict:
    codec = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)
    rtt = np.zeros(n)
    other_frames = 0
    child = _start_echo(child_link, BINDING)
    try:
        await_hello(link, child, lambda f: any(m.get_type() == "HEARTBEAT"
                                               for m in codec.decode(f)),
                    "echo controller", "HEARTBEAT", timeout=60.0)
        for k in range(warmup + n):
            want = mc.usec(k * PERIOD_S)
            sent = time.perf_counter()
            link.send(codec.encode(mc.odometry(k * PERIOD_S, STATE)))
            got = None
            deadline = time.monotonic() + timeout
            while got is None:
                frame = link.recv(max(0.0, deadline - time.monotonic()))
                if frame is None:
                    raise RuntimeError(f"no answer to sample {k} within {timeout} s")
                for m in codec.decode(frame):
                    if m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == want:
                        got = time.perf_counter()
                    else:
                        other_frames += 1
            if k >= warmup:
                rtt[k - warmup] = got - sent
        off = mc.heartbeat("generic")
        off.system_status = mc.mav.MAV_STATE_POWEROFF
        link.send(codec.encode(off))
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    return {"n": n, "warmup": warmup, **_pcts_ms(rtt), "other_frames": other_frames,
            "child_exit": child.returncode}


def run(n_round_trips: int = 2000, n_codec: int = 20000) -> dict:
    """Round trip over loopback UDP between two processes, and in-process codec cost."""
    return {"rtt": round_trips(n_round_trips), "codec": codec_cost(n_codec)}


def run_serial(n_round_trips: int = 2000) -> dict:
    return {"rtt": serial_round_trips(n_round_trips)}


def run_signing(n_frames: int = 20000) -> dict:
    return signing_cost(n_frames)


def _echo_main(argv: list[str]) -> int:
    """The child: hil's ControllerEndpoint answering every sample with a zero command."""
    from hil.transports.mavlink.endpoint import ControllerEndpoint

    ap = argparse.ArgumentParser(prog="benchmarks.bench_mavlink")
    ap.add_argument("--echo", action="store_true", required=True)
    ap.add_argument("--link", required=True)
    ap.add_argument("--binding", required=True)
    ap.add_argument("--idle-timeout", type=float, default=10.0)
    args = ap.parse_args(argv)
    endpoint = ControllerEndpoint(args.link, args.binding, args.idle_timeout)
    zero = {name: 0.0 for name in endpoint.binding.actuators}
    return endpoint.serve(lambda t, signals: (zero, {}))


if __name__ == "__main__":
    sys.exit(_echo_main(sys.argv[1:]))
