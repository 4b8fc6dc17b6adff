"""Scenario schema of link impairments, controller faults and the failsafe.

```toml
[link.impair.to_controller]           # or to_plant: the direction names who receives
delay_ms = 20.0
jitter = { dist = "normal", sigma_ms = 5.0 }   # uniform: low_ms, high_ms | lognormal: mu, sigma
                                               # (of ln ms) | trace: file (one delay in ms a line)
loss = 0.05                           # Bernoulli probability
burst_loss = { p_gb = 0.01, p_bg = 0.3, loss_good = 0.0, loss_bad = 1.0 }   # Gilbert-Elliott
duplicate = 0.02
reorder = false                       # false: jitter never swaps frames (FIFO)
corrupt = { p = 0.01, bits = 1 }
outages = [[10.0, 10.5]]              # [start, end) in simulated seconds

[[controller_faults]]
kind = "pause"                        # pause (t, duration) | kill (t) | compute_delay (lockstep:
t = 20.0                              #   factor | fixed_ms | trace = file)
duration = 0.5

[failsafe]
timeout = 0.5                         # s without a valid command
action = "hold"                       # hold | zero | command
command = { tau_u = 0.0 }
```
"""

from __future__ import annotations

import math
from pathlib import Path

from hil.errors import ConfigError, Problem
from hil.impair import DIRECTIONS, JITTER_KINDS, BurstLoss, ImpairmentSpec, Jitter
from hil.toml_file import path_problem, read_bounded
from testbench.running.controller_faults import KINDS, ComputeDelay, ControllerFault
from testbench.running.failsafe import ACTIONS, FailsafeSpec
from testbench.scenario.problems import Problems

MAX_TRACE_LINES = 1_000_000
IMPAIR_KEYS = {"delay_ms", "jitter", "loss", "burst_loss", "duplicate", "reorder", "corrupt",
               "outages"}
JITTER_KEYS = {"uniform": {"low_ms", "high_ms"}, "normal": {"sigma_ms"},
               "lognormal": {"mu", "sigma"}, "trace": {"file"}}


class _Ctx(Problems):
    """The shared collector plus the scenario's folder, against which trace files are read."""

    def __init__(self, file: str, base: Path, problems: list[Problem]) -> None:
        super().__init__(file, problems)
        self.base = base

    def trace(self, name: object, path: str) -> tuple[float, ...]:
        """A recorded delay trace: one number (ms) a line; '#' starts a comment."""
        if not isinstance(name, str) or path_problem(name) is not None:
            why = path_problem(name) if isinstance(name, str) else None
            self.bad(path, name[:200] if isinstance(name, str) else name,
                     "the path of a trace file (one delay in ms a line)"
                     + (f": {why}" if why else ""))
            return ()
        p = Path(name) if Path(name).is_absolute() else self.base / name
        try:
            lines = read_bounded(p, "trace file").splitlines()
        except ConfigError as exc:
            why = exc.problems[0].expected
            if why == "an existing trace file":
                why = f"an existing trace file (looked for {p})"
            self.bad(path, name, why)
            return ()
        if len(lines) > MAX_TRACE_LINES:
            self.bad(path, name, f"a trace file of at most {MAX_TRACE_LINES} lines")
            return ()
        values = []
        for i, line in enumerate(lines, 1):
            text = line.split("#")[0].strip()
            if not text:
                continue
            try:
                v = float(text)
            except ValueError:
                v = math.nan
            if not math.isfinite(v) or v < 0:
                self.bad(f"{path} ({p}:{i})", text, "a delay in ms >= 0")
                return ()
            values.append(v * 1e-3)
        if not values:
            self.bad(path, name, "a trace file with at least one delay")
        return tuple(values)


def parse_impairments(link: dict, file: str, base: Path,
                      problems: list[Problem]) -> dict[str, ImpairmentSpec]:
    """`[link.impair.<direction>]` tables -> one spec per direction (null where absent)."""
    c = _Ctx(file, base, problems)
    impair = link.get("impair", {})
    out = {d: ImpairmentSpec() for d in DIRECTIONS}
    if not isinstance(impair, dict):
        c.bad("link.impair", impair, f"a table with {list(DIRECTIONS)}")
        return out
    for direction, table in impair.items():
        path = f"link.impair.{direction}"
        if direction not in DIRECTIONS:
            c.bad(path, table, f"a direction: one of {list(DIRECTIONS)}")
        elif not isinstance(table, dict):
            c.bad(path, table, "a table of impairments")
        else:
            out[direction] = _spec(c, table, path)
    return out


def _spec(c: _Ctx, t: dict, path: str) -> ImpairmentSpec:
    c.unknown(t, IMPAIR_KEYS, path)
    reorder = t.get("reorder", False)
    if not isinstance(reorder, bool):
        c.bad(f"{path}.reorder", reorder, "true or false")
        reorder = False
    corrupt = t.get("corrupt", {"p": 0.0})
    p_corrupt, bits = 0.0, 1
    if isinstance(corrupt, dict):
        c.unknown(corrupt, {"p", "bits"}, f"{path}.corrupt")
        p_corrupt = c.in_range(corrupt, "p", f"{path}.corrupt", 0.0, 0.0, 1.0)
        bits = int(c.in_range(corrupt, "bits", f"{path}.corrupt", 1, 1, 64))
    else:
        c.bad(f"{path}.corrupt", corrupt, "{ p = probability, bits = count }")
    return ImpairmentSpec(
        delay=c.in_range(t, "delay_ms", path, 0.0, 0.0) * 1e-3, jitter=_jitter(c, t, path),
        loss=c.in_range(t, "loss", path, 0.0, 0.0, 1.0), burst=_burst(c, t, path),
        duplicate=c.in_range(t, "duplicate", path, 0.0, 0.0, 1.0), reorder=reorder,
        corrupt=p_corrupt, corrupt_bits=bits, outages=_outages(c, t, path))


def _jitter(c: _Ctx, t: dict, path: str) -> Jitter | None:
    j = t.get("jitter")
    if j is None:
        return None
    key = f"{path}.jitter"
    if not isinstance(j, dict) or j.get("dist") not in JITTER_KINDS:
        c.bad(f"{key}.dist", j.get("dist") if isinstance(j, dict) else j,
              f"one of {list(JITTER_KINDS)}")
        return None
    dist = j["dist"]
    c.unknown(j, JITTER_KEYS[dist] | {"dist"}, key)
    if dist == "uniform":
        low = c.in_range(j, "low_ms", key, 0.0)
        high = c.in_range(j, "high_ms", key, 0.0)
        if high < low:
            c.bad(f"{key}.high_ms", high, f"high_ms >= low_ms ({low})")
        return Jitter("uniform", low=low * 1e-3, high=high * 1e-3)
    if dist == "normal":
        return Jitter("normal", sigma=c.in_range(j, "sigma_ms", key, None, 0.0) * 1e-3)
    if dist == "lognormal":
        return Jitter("lognormal", mu=c.in_range(j, "mu", key, None),
                      sigma=c.in_range(j, "sigma", key, None, 0.0))
    return Jitter("trace", trace=c.trace(j.get("file"), f"{key}.file"))


def _burst(c: _Ctx, t: dict, path: str) -> BurstLoss | None:
    b = t.get("burst_loss")
    if b is None:
        return None
    key = f"{path}.burst_loss"
    if not isinstance(b, dict):
        c.bad(key, b, "{ p_gb, p_bg, loss_good, loss_bad } probabilities")
        return None
    c.unknown(b, {"p_gb", "p_bg", "loss_good", "loss_bad"}, key)
    if "loss" in t:
        c.bad(f"{path}.loss", t["loss"], "either loss or burst_loss, not both")
    return BurstLoss(c.in_range(b, "p_gb", key, None, 0.0, 1.0),
                     c.in_range(b, "p_bg", key, None, 0.0, 1.0),
                     c.in_range(b, "loss_good", key, 0.0, 0.0, 1.0),
                     c.in_range(b, "loss_bad", key, 1.0, 0.0, 1.0))


def _outages(c: _Ctx, t: dict, path: str) -> tuple[tuple[float, float], ...]:
    raw = t.get("outages", [])
    out = []
    if not isinstance(raw, list):
        c.bad(f"{path}.outages", raw, "a list of [start, end] pairs in s")
        return ()
    for i, w in enumerate(raw):
        key = f"{path}.outages[{i}]"
        if (not isinstance(w, list) or len(w) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in w)):
            c.bad(key, w, "[start, end] in s")
        elif w[0] < 0 or w[1] <= w[0]:
            c.bad(key, w, "0 <= start < end (an outage must end after it starts)")
        else:
            out.append((float(w[0]), float(w[1])))
    return tuple(out)


def parse_controller_faults(doc: dict, file: str, base: Path, problems: list[Problem]
                            ) -> tuple[tuple[ControllerFault, ...], ComputeDelay | None]:
    c = _Ctx(file, base, problems)
    raw = doc.get("controller_faults", [])
    if not isinstance(raw, list):
        c.bad("controller_faults", raw, "an array of tables ([[controller_faults]])")
        return (), None
    faults, delay = [], None
    for i, f in enumerate(raw):
        path = f"controller_faults[{i}]"
        kind = c.one_of(f"{path}.kind", f.get("kind") if isinstance(f, dict) else None, KINDS)
        if kind is None:
            continue
        if kind == "compute_delay":
            c.unknown(f, {"kind", "factor", "fixed_ms", "trace"}, path)
            if sum(k in f for k in ("factor", "fixed_ms", "trace")) != 1:
                c.bad(path, {k: v for k, v in f.items() if k != "kind"},
                      "exactly one of factor, fixed_ms, trace")
                continue
            if delay is not None:
                c.bad(path, kind, "at most one compute_delay")
            delay = ComputeDelay(
                factor=c.in_range(f, "factor", path, 0.0, 0.0) if "factor" in f else 0.0,
                fixed=c.in_range(f, "fixed_ms", path, 0.0, 0.0) * 1e-3 if "fixed_ms" in f else 0.0,
                trace=c.trace(f["trace"], f"{path}.trace") if "trace" in f else ())
            continue
        c.unknown(f, {"kind", "t", "duration"} if kind == "pause" else {"kind", "t"}, path)
        t = c.in_range(f, "t", path, None, 0.0)
        duration = c.in_range(f, "duration", path, None, 0.0) if kind == "pause" else 0.0
        if kind == "pause" and duration <= 0:
            c.bad(f"{path}.duration", f.get("duration"), "a pause duration > 0 s")
        faults.append(ControllerFault(kind, t, duration))
    return tuple(faults), delay


def parse_failsafe(doc: dict, file: str, actuators: list[str],
                   problems: list[Problem]) -> FailsafeSpec | None:
    c = _Ctx(file, Path("."), problems)
    t = doc.get("failsafe")
    if t is None:
        return None
    if not isinstance(t, dict):
        c.bad("failsafe", t, "a table with timeout and action")
        return None
    c.unknown(t, {"timeout", "action", "command"}, "failsafe")
    timeout = c.in_range(t, "timeout", "failsafe", None, 0.0)
    if timeout <= 0:
        c.bad("failsafe.timeout", t.get("timeout"), "a timeout > 0 s")
    action = c.one_of("failsafe.action", t.get("action", "hold"), ACTIONS)
    command = t.get("command", {})
    if not isinstance(command, dict):
        c.bad("failsafe.command", command, "a table of actuator = value")
        command = {}
    for name, value in command.items():
        if name not in actuators:
            c.bad(f"failsafe.command.{name}", value, f"an actuator signal: one of {actuators}")
        elif not isinstance(value, int | float) or isinstance(value, bool):
            c.bad(f"failsafe.command.{name}", value, "a number")
    if action == "command" and not command:
        c.bad("failsafe.command", None, "the command to apply when action = 'command'")
    return FailsafeSpec(timeout, action or "hold",
                        {k: float(v) for k, v in command.items()
                         if isinstance(v, int | float) and k in actuators})
