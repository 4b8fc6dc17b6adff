"""`hilbench run SCENARIO`: one run, its summary table, and the verdict as the exit code."""

from __future__ import annotations

import argparse
import json
import sys
import time
import tomllib
from pathlib import Path

from testbench.results.criteria import METRICS, by_column, value

EXIT_PASS, EXIT_FAIL = 0, 1
AXES = ("x", "y", "z", "psi")  # the axes the table's MSE row names
GRACE_S = 20.0  # testbench.running.supervisor.GRACE_S (not imported: it loads the run)


def _fmt(value, digits: int = 4) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _triple(block: dict, keys=("p50", "p99", "max")) -> str:
    return "/".join(_fmt(block.get(k), 3) for k in keys)


def _mse_row(result: dict) -> tuple[str, str]:
    """One row for the per-axis MSEs the table has, naming only the axes this run has."""
    axes = [(m.column.removeprefix("mse_"), value(result, m.path)) for m in METRICS
            if m.column.startswith("mse_")]
    shown = [(a, v) for a, v in axes if v is not None]
    return (f"MSE {', '.join(a for a, _ in shown or axes)}",
            ", ".join(_fmt(v) for _, v in shown) or "-")


def _signal_rows(result: dict) -> list[tuple[str, str]]:
    """RMSE of the signals the table's axes do not cover ([reference.signals]), and the
    overshoot of every signal whose reference has a step."""
    tr = (result.get("metrics") or {}).get("tracking") or {}
    rows = []
    other = {k: v for k, v in (tr.get("rmse") or {}).items() if k not in AXES}
    if other:
        rows.append((f"RMSE {', '.join(other)}", ", ".join(_fmt(v) for v in other.values())))
    over = tr.get("overshoot") or {}
    if over:
        rows.append((f"overshoot {', '.join(over)}", ", ".join(_fmt(v) for v in over.values())))
    return rows


def _one(result: dict, column: str) -> tuple[str, str]:
    m = by_column(column)
    return m.label, _fmt(value(result, m.path))


def summary_table(result: dict) -> str:
    """A short human summary of result.json (labels and paths from the metrics table)."""
    ti = result.get("metrics", {}).get("timing", {})
    base = "wall" if result["clock"] == "realtime" else "sim"
    rows = [
        ("scenario", result["scenario"]),
        ("verdict", result["verdict"].upper()),
        ("clock / seed", f"{result['clock']} / {result['seed']}"),
        ("sim / wall", f"{_fmt(result['sim_s'])} s / {_fmt(result['wall_s'])} s "
                       f"(x{_fmt(result['realtime_factor'], 3)})"),
        _mse_row(result),
        *_signal_rows(result),
        _one(result, "rmse_pos_m"),
        ("solve ms p50/p99/max", _triple(ti.get("solve_ms", {}))),
        (f"latency ms p50/p99 ({base})", _triple(ti.get("latency_ms", {}), ("p50", "p99"))),
        ("answer ms p50/p99 (wall)", _triple(ti.get("latency_wall_ms", {}), ("p50", "p99"))),
        _one(result, "deadline_miss_ratio"),
        _one(result, "saturation_fraction"),
    ]
    bus = result.get("transport", {}).get("bus", {})
    if bus.get("host_local") is False:
        rows.append(("CAN bus", f"{bus['address']} can leave this host (not an "
                                "interface-local ff01::/16 group)"))
    width = max(len(k) for k, _ in rows)
    lines = [f"  {k:<{width}}  {v}" for k, v in rows]
    lines += [f"  - {r}" for r in result.get("reasons", [])]
    return "\n".join(lines)


def one_line(result: dict) -> str:
    """The run in one line: verdict, scenario, simulated and wall time, position RMSE."""
    rmse = value(result, "tracking.rmse_pos_m")
    track = f", position RMSE {_fmt(rmse)} m" if rmse is not None else ""
    return (f"{result['verdict'].upper()} {result['scenario']}: {_fmt(result['sim_s'])} s "
            f"simulated in {_fmt(result['wall_s'])} s (x{_fmt(result['realtime_factor'], 3)})"
            f"{track}")


def cmd_run(args: argparse.Namespace) -> int:
    from testbench.running.out_dir import OutputError, refuse_reuse
    from testbench.running.supervisor import run_supervised  # not the run's modules (the
    from testbench.scenario.schema import load_scenario  # worker's, beside its controller)

    if args.live is not None:  # Foxglove WebSocket server in the run (testbench.foxglove.live)
        from testbench.foxglove.live import check, parse, request

        host, port = parse(args.live)
        check(host, port)
        request(host, port)
    overrides = {"clock": args.clock, "seed": args.seed, "duration": args.duration,
                 **set_overrides(args.scenario, args.set or [])}
    scenario = load_scenario(args.scenario, overrides)
    out = Path(args.out) if args.out else Path("runs") / scenario.name
    say = (lambda text: print(text, file=sys.stderr)) if args.json else print
    try:
        refuse_reuse(out, force=args.force)
        if args.in_process:  # debugging, and the benchmark's side-by-side
            from testbench.running.run import run_scenario

            outcome = run_scenario(scenario, out, external=args.external, handle_signals=True,
                                   clear_previous=args.force, say=say)
        else:
            line = ProgressLine(scenario, sys.stderr, enabled=not args.quiet)
            try:
                outcome = run_supervised(scenario, out, external=args.external, say=say,
                                         handle_signals=True, clear_previous=args.force,
                                         memory_limit_mb=args.memory_limit_mb,
                                         grace_s=args.stop_grace, watch=line.update)
            finally:
                line.close()
    except OutputError as exc:
        print(f"hilbench: {exc}", file=sys.stderr)
        return exc.exit_code
    if args.json:
        print(json.dumps(outcome.result, indent=2))
        print(one_line(outcome.result), file=sys.stderr)
    else:
        print(summary_table(outcome.result))
        print(f"  log: {out / 'log.mcap'}\n  result: {out / 'result.json'}")
        print(one_line(outcome.result))
    return EXIT_PASS if outcome.result["verdict"] == "pass" else EXIT_FAIL


def set_overrides(scenario_path: str, pairs: list[str]) -> dict[str, object]:
    """`--set KEY=VALUE` -> {dotted key: value}: the keys a campaign axis may set
    (testbench.campaign.keys), checked the same way, every problem at once; VALUE is read
    as a TOML value (`2`, `0.5`, `true`, `[1, 2]`, `"text"`), else taken as a string."""
    from hil.errors import ConfigError, Problem
    from hil.toml_file import read_toml
    from testbench.campaign.keys import check_key

    if not pairs:
        return {}
    base = read_toml(Path(scenario_path), "scenario file")[1]
    out: dict[str, object] = {}
    problems = []
    for pair in pairs:
        key, eq, text = pair.partition("=")
        key = key.strip()
        expected = (check_key(base, key) if eq and key and "" not in key.split(".")
                    else "KEY=VALUE with a dotted scenario key, e.g. link.impair.to_plant.loss=0.1")
        if expected:
            problems.append(Problem(scenario_path, f"--set {key}", pair, expected))
            continue
        try:
            out[key] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text
    if problems:
        raise ConfigError(problems)
    return out


class ProgressLine:
    """Simulated time, real-time factor and the verdict so far, from the worker's shared
    block: rewritten in place every wake-up on a terminal, one line every LINE_S otherwise
    (the first after LINE_S, so a short run or an early failure prints none)."""

    LINE_S = 5.0

    def __init__(self, scenario, stream, enabled: bool = True) -> None:
        from testbench.results.criteria import effective

        self.scenario, self.stream, self.enabled = scenario, stream, enabled
        self.tty = stream.isatty()
        limits = effective(scenario.criteria)
        self.max_deaths = limits.get("max_controller_deaths", 0)
        self.max_stalls = limits.get("max_controller_stalls", 0)
        self.last = time.monotonic()  # not a terminal: the first line after LINE_S
        self.drawn = False

    def so_far(self, block) -> str:
        if block.deaths > self.max_deaths:
            return "FAIL (controller died)"
        if block.stalls > self.max_stalls:
            return "FAIL (controller stalled)"
        if block.commands == 0:
            return "no command yet"
        return "pass so far"

    def text(self, block) -> str:
        wall = time.monotonic() - block.loop_t0 if block.loop_t0 > 0 else 0.0
        rtf = f"x{block.sim_s / wall:.3g}" if wall > 0 else "x-"
        return (f"t = {block.sim_s:.1f} / {self.scenario.duration:g} s  {rtf} real time  "
                f"{block.commands} commands  {self.so_far(block)}")

    def update(self, block) -> None:
        if not self.enabled or block.loop_t0 <= 0:  # not looping yet (starting up)
            return
        now = time.monotonic()
        if self.tty:
            self.stream.write("\r" + self.text(block) + "\x1b[K")
            self.drawn = True
        elif now - self.last >= self.LINE_S:
            self.stream.write(self.text(block) + "\n")
            self.last = now
        else:
            return
        self.stream.flush()

    def close(self) -> None:
        if self.drawn:
            self.stream.write("\r\x1b[K")
            self.stream.flush()


def register(sub) -> None:
    run = sub.add_parser("run", help="run one scenario")
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--out", help="output folder (default runs/<scenario name>)")
    run.add_argument("--clock", choices=("lockstep", "realtime"),
                     help="override the scenario's clock")
    run.add_argument("--seed", type=int, help="override the scenario's seed")
    run.add_argument("--duration", type=_duration, metavar="S",
                     help="override the scenario's duration (simulated seconds)")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override any scenario key, dotted as a campaign axis names it "
                          "(e.g. link.impair.to_plant.loss=0.1, plant.parameters.wind_n=3); "
                          "VALUE is a TOML value; repeatable")
    run.add_argument("--quiet", action="store_true",
                     help="no progress line on stderr (the summary is still printed)")
    run.add_argument("--json", action="store_true",
                     help="print result.json to stdout and nothing else (progress and the "
                          "one-line summary go to stderr)")
    run.add_argument("--external", action="store_true",
                     help="do not start the controller: wait for one started by hand")
    run.add_argument("--force", action="store_true",
                     help="replace a run already in the output folder (its result.json, "
                          "log.mcap, log.mcap.damaged, controller.log, error.txt and can.* are "
                          "removed first)")
    run.add_argument("--memory-limit-mb", type=_positive, metavar="MB",
                     help="address-space limit of the plant worker (RLIMIT_AS; overrides the "
                          "scenario's [run] memory_limit_mb): a leaking FMU ends the run as an "
                          "error instead of taking the machine")
    run.add_argument("--stop-grace", type=_grace, default=GRACE_S, metavar="S",
                     help="after SIGINT or SIGTERM, seconds the plant worker has to end the "
                          f"run itself before it is killed (default {GRACE_S:g})")
    run.add_argument("--in-process", action="store_true",
                     help="run the plant in this process, without a supervising parent "
                          "(debugging, benchmarks): a crashing FMU then takes the run down")
    run.add_argument("--live", nargs="?", const="", metavar="[HOST:]PORT",
                     help="serve the run's Foxglove topics over the Foxglove WebSocket "
                          "protocol while it runs (default 127.0.0.1:8765)")
    run.set_defaults(fn=cmd_run)


def _duration(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0:  # NaN fails too; the scenario's own bound is checked on load
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def _grace(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0.1 <= value <= 3600:
        raise argparse.ArgumentTypeError(f"expected seconds from 0.1 to 3600, got {text!r}")
    return value


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 64 <= value <= 1 << 24:  # NaN fails too
        raise argparse.ArgumentTypeError(f"expected a number of MB from 64 to {1 << 24}, "
                                         f"got {text!r}")
    return value
