"""``python -m benchmarks``: every performance number of the walking skeleton, as one JSON.

Why one command in one process: the numbers are only comparable when they come from the same
machine state, and a single document is easy to keep next to a commit. The JSON goes to
stdout (and ``--out FILE``), progress to stderr. Sections run in a fixed order; a section
that fails is recorded with its error and the rest still run (exit code 1).

    python -m benchmarks [--quick] [--only fmu_step,nmpc] [--skip-realtime] [--out FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import json
import math
import os
import platform
import shlex
import sys
import time
import traceback
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

from benchmarks import (
    bench_audit,
    bench_campaign,
    bench_can,
    bench_etmpc,
    bench_fmu,
    bench_foxglove,
    bench_helicopter,
    bench_impair,
    bench_log,
    bench_loop,
    bench_mavlink,
    bench_nmpc,
    bench_realtime,
    bench_rov_nmpc,
    bench_soak,
    bench_supervised,
    bench_tricopter,
    speed,
)

NMPC_P99_MS = 2.0
NMPC_MIN_RATIO = 5.0

# name -> (full size, --quick size); each section function takes its size dict
SIZES: dict[str, tuple[dict, dict]] = {
    "fmu_step": ({"n_steps": 20000}, {"n_steps": 2000}),
    "nmpc": ({"n_samples": 600, "include_jit": True}, {"n_samples": 60, "include_jit": False}),
    "etmpc": ({"duration": 100.0}, {"duration": 10.0}),
    "mavlink_rtt": ({"n_round_trips": 2000, "n_codec": 20000},
                    {"n_round_trips": 200, "n_codec": 2000}),
    "mavlink_serial_rtt": ({"n_round_trips": 2000}, {"n_round_trips": 200}),
    "mavlink_signing": ({"n_frames": 20000}, {"n_frames": 2000}),
    "can_rtt": ({"n_round_trips": 2000}, {"n_round_trips": 200}),
    "can_lockstep": ({"duration": None}, {"duration": 10.0, "n_codec": 1000,
                                          "n_round_trips": 200}),
    "lockstep_case1": ({"duration": None}, {"duration": None}),
    "log": ({}, {}),
    "supervised": ({"pairs": 3}, {"pairs": 1}),
    "foxglove": ({"pairs": 3, "duration": None}, {"pairs": 1, "duration": 10.0}),
    "realtime_case1": ({"duration": 60.0}, {"duration": 5.0}),
    "realtime_arrival": ({"duration": 60.0}, {"duration": 5.0}),
    "audit": ({"n_messages": 1_000_000}, {"n_messages": 100_000}),
    "impairment": ({"n_frames": 20000}, {"n_frames": 2000}),
    "rov_nmpc": ({"n_samples": 3000, "n_ipopt": 500}, {"n_samples": 300, "n_ipopt": 50}),
    "campaign": ({"n_cases": 100, "duration": 2.0}, {"n_cases": 10, "duration": 1.0}),
    "campaign_dask": ({"n_cases": 1000, "duration": 0.5}, {"n_cases": 40, "duration": 0.5}),
    "helicopter": ({"duration": 10.0, "lockstep_s": 60.0}, {"duration": 2.0, "lockstep_s": 10.0}),
    "tricopter": ({"n_samples": 3600, "n_ipopt": 600, "duration": 60.0},
                  {"n_samples": 400, "n_ipopt": 60, "duration": 5.0}),
    "field_robot": ({"n_samples": 500, "n_ipopt": 500}, {"n_samples": 100, "n_ipopt": 100}),
    "soak": ({"duration": 600.0, "restart_s": 60.0}, {"duration": 60.0, "restart_s": 20.0}),
}
# Sections that run only when named in --only: the soak takes ten minutes of wall time, the
# 1,000-case Dask campaign about twenty.
OPT_IN = {"soak", "campaign_dask"}


def fmu_step(n_steps: int) -> dict:
    return bench_fmu.run(n_steps)


def nmpc(n_samples: int, include_jit: bool, seed: int = 0) -> dict:
    """bench_nmpc plus its targets: RTI p99 <= 2 ms, IPOPT/RTI (p99) >= 5; at Np = 20 the
    KKT RTI's p99 <= 0.5 ms (wall and CPU) and IPOPT/RTI (p99) >= 20."""
    res = bench_nmpc.run(n_samples, seed, include_jit=include_jit)
    p99, ratio = res["nmpc_rti"]["p99_ms"], res["ipopt_over_rti_p99"]
    res["targets"] = {
        "rti_p99_ms": bench_loop.target(p99, NMPC_P99_MS, p99 <= NMPC_P99_MS),
        "ipopt_over_rti_p99": bench_loop.target(ratio, NMPC_MIN_RATIO, ratio >= NMPC_MIN_RATIO),
    }
    if "np20" in res:  # issue 15 target 8: Np = 20, KKT RTI
        res["targets"].update(bench_nmpc.np20_targets(res, bench_loop.target))
    return res


def mavlink_rtt(n_round_trips: int, n_codec: int) -> dict:
    return bench_mavlink.run(n_round_trips, n_codec)


def lockstep_case1(duration: float | None) -> dict:
    return bench_loop.lockstep(duration)


def realtime_case1(duration: float) -> dict:
    return bench_loop.realtime(duration)


def audit(n_messages: int) -> dict:
    return bench_audit.run(n_messages)


def impairment(n_frames: int) -> dict:
    return bench_impair.run(n_frames)


def rov_nmpc(n_samples: int, n_ipopt: int) -> dict:
    return bench_rov_nmpc.run(n_samples=n_samples, n_ipopt=n_ipopt)


SECTIONS: dict[str, Callable[..., dict]] = {
    "fmu_step": fmu_step, "nmpc": nmpc, "etmpc": bench_etmpc.run, "mavlink_rtt": mavlink_rtt,
    "mavlink_serial_rtt": bench_mavlink.run_serial, "mavlink_signing": bench_mavlink.run_signing,
    "can_rtt": bench_can.run, "can_lockstep": bench_can.run_lockstep,
    "lockstep_case1": lockstep_case1, "log": bench_log.run,
    "supervised": bench_supervised.run, "realtime_case1": realtime_case1, "audit": audit,
    "impairment": impairment, "rov_nmpc": rov_nmpc, "campaign": bench_campaign.run,
    "campaign_dask": bench_campaign.run_dask,
    "helicopter": bench_helicopter.run, "tricopter": bench_tricopter.run,
    "soak": bench_soak.run, "foxglove": bench_foxglove.run,
    "realtime_arrival": bench_realtime.run,
    "field_robot": bench_tricopter.run_field_robot,
}


def machine() -> dict:
    """Enough to tell two machines (and two loads) apart."""
    versions = {}
    for pkg in ("fmpy", "casadi", "numpy", "pymavlink", "mcap", "orjson"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            versions[pkg] = metadata.version(pkg)
    return {"cpu_count": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "machine": platform.machine(),
            "processor": platform.processor(), "loadavg_at_start": list(os.getloadavg()),
            "packages": versions, "speed_at_start": speed.probe()}


def collect_targets(doc: dict) -> dict[str, bool]:
    """Every section's targets flattened to `section.name -> met`."""
    out = {}
    for name in SECTIONS:
        for key, t in (doc.get(name) or {}).get("targets", {}).items():
            out[f"{name}.{key}"] = t["met"]
    return out


def json_safe(value):
    """NaN/Inf -> None and numpy scalars -> Python, so the document is strict JSON."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str | bytes):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small sizes, a smoke run (< 60 s)")
    ap.add_argument("--only", default="", help=f"comma-separated sections of {list(SECTIONS)}")
    ap.add_argument("--out", type=Path, help="also write the JSON to this file")
    ap.add_argument("--skip-realtime", action="store_true",
                    help="leave out realtime_case1 (it takes its duration in wall time)")
    args = ap.parse_args(argv)
    names = ([n.strip() for n in args.only.split(",") if n.strip()]
             or [n for n in SECTIONS if n not in OPT_IN])
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        ap.error(f"--only: unknown section(s) {unknown}; known: {list(SECTIONS)}")
    if args.skip_realtime:
        names = [n for n in names
                 if n not in ("realtime_case1", "realtime_arrival", "soak")]
    args.sections = [n for n in SECTIONS if n in names]  # always the fixed order
    return args


def run_all(args: argparse.Namespace, argv: list[str]) -> dict:
    t_start = time.monotonic()
    doc: dict = {
        "benchmark": "hilbench walking skeleton",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "command": shlex.join(["python", "-m", "benchmarks", *argv]),
        "quick": args.quick, "machine": machine(), "sizes": {}, "section_s": {},
        "section_speed": {},
    }
    for i, name in enumerate(args.sections, 1):
        size = SIZES[name][1 if args.quick else 0]
        doc["sizes"][name] = size
        print(f"[{i}/{len(args.sections)}] {name} {size} ...", file=sys.stderr, flush=True)
        before = speed.probe()
        t0 = time.monotonic()
        try:
            with contextlib.redirect_stdout(sys.stderr):
                doc[name] = SECTIONS[name](**size)
        except Exception as exc:  # record and go on: one broken section loses one section
            doc[name] = {"error": f"{type(exc).__name__}: {exc}",
                         "traceback": traceback.format_exc()}
            print(doc[name]["traceback"], file=sys.stderr)
        doc["section_s"][name] = time.monotonic() - t0
        after = speed.probe()
        doc["section_speed"][name] = {"before": before, "after": after,
                                      "drift": speed.drift(before, after)}
        print(f"    {name}: {doc['section_s'][name]:.1f} s", file=sys.stderr, flush=True)
    doc["targets_met"] = collect_targets(doc)
    doc["all_targets_met"] = all(doc["targets_met"].values())
    doc["errors"] = [n for n in args.sections if "error" in doc[n]]
    doc["total_s"] = time.monotonic() - t_start
    return doc


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    doc = run_all(args, argv)
    text = json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n"
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    sys.stdout.write(text)
    return 1 if doc["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
