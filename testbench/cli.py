"""`hilbench`: the command line. Errors a user can fix become one clear message and exit 2."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.errors import ConfigError, HilError

EXIT_PASS, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


def _fmt(value, digits: int = 4) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def summary_table(result: dict) -> str:
    """A short human summary of result.json."""
    m = result.get("metrics", {})
    tr, ti, co = m.get("tracking", {}), m.get("timing", {}), m.get("control", {})
    mse = tr.get("mse", {})
    rows = [
        ("scenario", result["scenario"]),
        ("verdict", result["verdict"].upper()),
        ("clock / seed", f"{result['clock']} / {result['seed']}"),
        ("sim / wall", f"{_fmt(result['sim_s'])} s / {_fmt(result['wall_s'])} s "
                       f"(x{_fmt(result['realtime_factor'], 3)})"),
        ("MSE x, y, psi", ", ".join(_fmt(mse.get(k)) for k in ("x", "y", "psi"))),
        ("position RMSE", f"{_fmt(tr.get('rmse_pos_m'))} m"),
        ("solve ms p50/p99/max", "/".join(_fmt(ti.get("solve_ms", {}).get(k), 3)
                                          for k in ("p50", "p99", "max"))),
        (f"latency ms p50/p99 ({'wall' if result['clock'] == 'realtime' else 'sim'})",
         "/".join(_fmt(ti.get("latency_ms", {}).get(k), 3) for k in ("p50", "p99"))),
        ("answer ms p50/p99 (wall)", "/".join(_fmt(ti.get("latency_wall_ms", {}).get(k), 3)
                                              for k in ("p50", "p99"))),
        ("deadline misses", _fmt(ti.get("deadline_miss_ratio"))),
        ("saturation", _fmt(co.get("saturation_fraction"))),
    ]
    width = max(len(k) for k, _ in rows)
    lines = [f"  {k:<{width}}  {v}" for k, v in rows]
    lines += [f"  - {r}" for r in result.get("reasons", [])]
    return "\n".join(lines)


def cmd_run(args: argparse.Namespace) -> int:
    from testbench.config import load_scenario
    from testbench.run import run_scenario

    scenario = load_scenario(args.scenario, {"clock": args.clock, "seed": args.seed})
    out = Path(args.out) if args.out else Path("runs") / scenario.name
    outcome = run_scenario(scenario, out, external=args.external)
    print(summary_table(outcome.result))
    print(f"  log: {out / 'log.mcap'}\n  result: {out / 'result.json'}")
    return EXIT_PASS if outcome.result["verdict"] == "pass" else EXIT_FAIL


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hilbench", description="FMU co-simulation and HIL "
                                 "testbench for vehicle controllers")
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one scenario")
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--out", help="output folder (default runs/<scenario name>)")
    run.add_argument("--clock", choices=("lockstep", "realtime"))
    run.add_argument("--seed", type=int)
    run.add_argument("--external", action="store_true",
                     help="do not start the controller: wait for one started by hand")
    run.set_defaults(fn=cmd_run)
    build = sub.add_parser("build", help="build the built-in plant FMUs (incremental)")
    build.add_argument("names", nargs="*")
    build.add_argument("--force", action="store_true")
    build.set_defaults(fn=cmd_build)
    return ap


def cmd_build(args: argparse.Namespace) -> int:
    from fmus.build import builtin_plants, ensure_fmu

    for name in args.names or builtin_plants():
        for version in (2, 3):
            print(ensure_fmu(name, version, force=args.force))
    return EXIT_PASS


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except ConfigError as exc:
        print("hilbench: configuration error:\n  " + "\n  ".join(map(str, exc.problems)),
              file=sys.stderr)
        return EXIT_USAGE
    except HilError as exc:
        print(f"hilbench: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("hilbench: interrupted", file=sys.stderr)
        return EXIT_FAIL
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return EXIT_FAIL


if __name__ == "__main__":
    sys.exit(main())
