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
from hil.link import Frame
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


# One lockstep ROV sample's frames (scenarios/rov/rov_docking_nmpc.toml): 4 NAV + SYNC from
# the plant, CTRL_TELEMETRY + 2 CTRL_REF + 6 THRn_CMD from the controller, 6 THRn_STATUS
SAMPLE_MIX = {"NAV_POS_XY": 1, "NAV_POS_Z_PSI": 1, "NAV_VEL_UV": 1, "NAV_VEL_WR": 1, "SYNC": 1,
              "CTRL_TELEMETRY": 1, "CTRL_REF_XY": 1, "CTRL_REF_ZPSI": 1, "THR1_CMD": 6,
              "THR1_STATUS": 6}
CODEC_TARGET_US = 5.0
LOCKSTEP_TARGET_RTF = 10.0
SCENARIO = REPO / "scenarios" / "rov" / "rov_docking_nmpc.toml"


def _mix_values(codec: CanCodec, name: str, k: int) -> dict[str, float]:
    """Values of every signal of a message, inside its range and changing with k."""
    out = {}
    for i, sig in enumerate(codec.message(name).signals):
        lo, hi = codec.range(name, sig.name)
        out[sig.name] = lo + (hi - lo) * (0.5 + 0.4 * math.sin(0.01 * k + i))
    return out


def codec_compare(n: int = 5000, dbc: Path | None = None) -> dict:
    """Encode + decode per frame (us, CPU time) of the compiled codec and of cantools, side
    by side in one run, per message of a lockstep sample and as that sample's mean frame."""
    if n <= 0:
        raise ValueError("n must be positive")
    dbc = dbc or SessionProtocol(load_session_binding(BINDING)).codec.path
    out: dict = {"n": n}
    for label, codec in (("compiled", CanCodec(dbc)), ("cantools", CanCodec(dbc, compiled=False))):
        per = {}
        for name in SAMPLE_MIX:
            values = [_mix_values(codec, name, k) for k in range(n)]
            t0 = time.process_time()
            frames = [codec.encode(name, v) for v in values]
            t1 = time.process_time()
            ok = sum(codec.decode(f) is not None for f in frames)
            t2 = time.process_time()
            if ok != n:
                raise RuntimeError(f"{label} {name}: decoded {ok} of {n}")
            per[name] = {"encode_us": (t1 - t0) / n * 1e6, "decode_us": (t2 - t1) / n * 1e6,
                         "encode_decode_us": (t2 - t0) / n * 1e6}
        frames_per_sample = sum(SAMPLE_MIX.values())
        mean = sum(per[m]["encode_decode_us"] * c for m, c in SAMPLE_MIX.items())
        out[label] = {"messages": per, "sample_frame_mean_us": mean / frames_per_sample}
    # the least any Python codec does per frame: bytes <-> int, a Frame, a dict of values
    data = [f.data for f in frames]
    t0 = time.process_time()
    for d in data:
        Frame(int.from_bytes(d, "little").to_bytes(8, "little"), 1)
        dict.fromkeys(("a", "b", "c"), 0.0)
    out["floor_us"] = (time.process_time() - t0) / len(data) * 1e6
    out["speedup_sample_frame_mean"] = (out["cantools"]["sample_frame_mean_us"]
                                        / out["compiled"]["sample_frame_mean_us"])
    return out


def bus_cost(n: int = 3000, burst: int = 10) -> dict:
    """CPU time per frame through two CanLinks in this process on a fresh udp_multicast
    address: one datagram per frame against one per burst (`batch=True`); the bus floor
    under a CAN sample (a sample moves about 20 frames in 3 bursts)."""
    proto = SessionProtocol(load_session_binding(BINDING))
    frames = [proto.command_frames(k % COUNTER_MODULO, {ACTUATOR: _setpoint(k)})[0]
              for k in range(burst)]
    out: dict = {"n_frames": n, "burst": burst}
    for label, batch in (("per_frame_datagram", False), ("batched", True)):
        address = CanAddress.fresh()
        kw = {"expected": proto.codec.frame_lengths(), "record": False}
        with CanLink(address, batch=batch, **kw) as tx, CanLink(address, **kw) as rx:
            rx.send(frames[0])  # each learns the other's tag (batches need it)
            if tx.recv(2.0) is None:
                raise RuntimeError("the two links do not hear each other")
            got = 0
            t0 = time.process_time()
            for _ in range(n // burst):
                for f in frames:
                    tx.send(f)
                tx.flush()
                for _ in frames:
                    got += rx.recv(2.0) is not None
            cpu = time.process_time() - t0
            stats = tx.stats()
        if got != (n // burst) * burst:
            raise RuntimeError(f"{label}: received {got} of {(n // burst) * burst}")
        out[label] = {"cpu_us_per_frame": cpu / got * 1e6,
                      "datagrams_sent": stats.get("datagrams_sent")}
    out["ratio_per_frame_over_batched"] = (out["per_frame_datagram"]["cpu_us_per_frame"]
                                           / out["batched"]["cpu_us_per_frame"])
    return out


def fmu_cost(n_steps: int = 12000, step: float = 0.005) -> dict:
    """CPU time of the ROV FMU's steps as the loop makes them (set thrusts, step, read the
    state): what a perfect lockstep loop cannot avoid."""
    from fmus.build import ensure_fmu
    from hil.binding import load_binding
    from hil.fmu.plant import FmuPlant

    binding = load_binding(BINDING)
    with FmuPlant(ensure_fmu("rov", 2), binding) as plant:
        plant.setup({})
        t0 = time.process_time()
        for k in range(n_steps):
            plant.set_actuators({s: 10.0 * math.sin(0.01 * k) for s in binding.actuators.values()})
            plant.do_step(k * step, step)
            plant.read_state()
        cpu = time.process_time() - t0
    return {"n_steps": n_steps, "cpu_s": cpu, "us_per_step": cpu / n_steps * 1e6}


def lockstep_rov(duration: float | None = None, scenario: Path = SCENARIO) -> dict:
    """`hilbench run SCENARIO --in-process` (ROV docking NMPC over CAN, lockstep) as a child
    process: the loop's real-time factor from result.json, and the CPU time of the run and
    its controller (wait4: the child and the children it reaped)."""
    import os
    import tempfile

    from benchmarks.bench_loop import scenario_copy

    with tempfile.TemporaryDirectory(prefix="bench-can-") as tmp:
        scen = scenario_copy(scenario, Path(tmp), duration=duration)
        out = Path(tmp) / "run"
        t0 = time.monotonic()
        child = subprocess.Popen([sys.executable, "-m", "testbench.cli", "run", str(scen),
                                  "--in-process", "--out", str(out)], cwd=REPO,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, usage = os.wait4(child.pid, 0)
        whole = time.monotonic() - t0
        err = child.stderr.read().decode(errors="replace") if child.stderr else ""
        child.returncode = os.waitstatus_to_exitcode(status)
        if child.returncode != 0 or not (out / "result.json").exists():
            raise RuntimeError(f"run exited {child.returncode}: {err[-2000:]}")
        res = json.loads((out / "result.json").read_text())
    m = res["metrics"]
    cpu = usage.ru_utime + usage.ru_stime
    frames = m["timing"]["frames"]
    return {"scenario": res["scenario"], "verdict": res["verdict"], "sim_s": res["sim_s"],
            "loop_wall_s": res["wall_s"], "realtime_factor": res["realtime_factor"],
            "whole_run_s": whole, "cpu_s_run_and_controller": cpu,
            "sim_over_cpu": res["sim_s"] / cpu if cpu > 0 else None,
            # per control sample, both processes; outside the solve: minus solve_total_s
            # (the solves' wall time, about their CPU in a lockstep run)
            "cpu_ms_per_sample": cpu / res["samples"] * 1e3 if res["samples"] else None,
            "cpu_ms_per_sample_outside_solve": ((cpu - m["control"]["solve_total_s"])
                                                / res["samples"] * 1e3) if res["samples"]
            else None,
            "samples": res["samples"], "steps": res["steps"],
            "solve_total_s": m["control"]["solve_total_s"],
            "solve_ms": m["timing"]["solve_ms"], "answer_wall_ms": m["timing"]["latency_wall_ms"],
            "frames_per_sample": (frames["sent"] / res["samples"]) if res["samples"] else None,
            "bus": res["transport"]["bus"]}


def run_lockstep(duration: float | None = None, n_codec: int = 5000,
                 n_round_trips: int = 1000) -> dict:
    """Issue 15 target 4: lockstep ROV over CAN at >= 10x real time, per-frame encode +
    decode <= 5 us; with the physical limit beside each (FMU steps + solves + one round trip
    per sample, measured in this run). Machine load matters: see `load_before`/`load_after`."""
    import os

    load_before = list(os.getloadavg())
    codec = codec_compare(n_codec)
    bus = bus_cost()
    rtt = round_trips(n_round_trips)
    run = lockstep_rov(duration)
    fmu = fmu_cost(run["steps"])
    rtt_s = rtt["p50_ms"] / 1e3
    floor_s = fmu["cpu_s"] + run["solve_total_s"] + run["samples"] * rtt_s
    limit_rtf = run["sim_s"] / floor_s
    frame_us = codec["compiled"]["sample_frame_mean_us"]
    thr = codec["compiled"]["messages"]["THR1_STATUS"]["encode_decode_us"]
    return {
        "codec": codec, "bus": bus, "rtt": rtt, "run": run, "fmu": fmu,
        "physical_limit": {"fmu_s": fmu["cpu_s"], "solve_s": run["solve_total_s"],
                           "round_trips_s": run["samples"] * rtt_s, "floor_s": floor_s,
                           "realtime_factor": limit_rtf},
        "load_before": load_before, "load_after": list(os.getloadavg()),
        "targets": {
            "lockstep_rov_can_rtf": {**bench_target(run["realtime_factor"], LOCKSTEP_TARGET_RTF),
                                     "physical_limit": limit_rtf,
                                     "cpu_ms_per_sample": run["cpu_ms_per_sample"],
                                     "cpu_ms_per_sample_outside_solve":
                                         run["cpu_ms_per_sample_outside_solve"]},
            "frame_encode_decode_us": {**bench_target(frame_us, CODEC_TARGET_US, below=True),
                                       "physical_limit": codec["floor_us"],
                                       "thr1_status_us": thr,
                                       "cantools_us": codec["cantools"]["sample_frame_mean_us"]},
        },
    }


def bench_target(value: float, goal: float, below: bool = False) -> dict:
    return {"value": value, "target": goal, "met": bool(value <= goal if below else value >= goal)}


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


def run(n_round_trips: int = 2000, n_codec: int = 5000) -> dict:  # the can_rtt section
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
