"""Actuator faults, sensor faults and scheduled signal events as pure, seeded filters.

The loop hands values in at the publish boundary and takes the filtered values out (PX4's
failure injection: a filter between what the plant produces and what the other side sees).
Nothing here reads files or knows a scenario, so every model can be checked against
hand-computed numbers, and the same inputs and seed give the same outputs. Windows are in
simulation time and half-open, [start, end). See docs/faults.md.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

EPS = 1e-9  # times come from t = k h: compare with a tolerance, never exactly

ACTUATOR_KINDS = ("saturation", "rate_limit", "bias", "gain", "stuck", "lag")
SENSOR_KINDS = ("noise", "bias", "dropout", "reduced_rate")
EVENT_ACTIONS = ("set", "bias", "gain", "ramp")
EVENT_GROUPS = ("actuators", "state", "parameters")
SOURCES = ("actuator_faults", "sensor_faults")

# one stage's model: (t, input, dt, first call in the window) -> output
StageFn = Callable[[float, float, float, bool], float]


@dataclass(frozen=True)
class Fault:
    """One actuator or sensor fault window on one signal; `kind` says which fields matter."""

    source: str  # "actuator_faults" or "sensor_faults": which chain, and the log's name
    index: int  # position in its scenario array (names it in the log, seeds its noise)
    signal: str
    kind: str
    start: float = 0.0
    end: float = math.inf
    value: float | None = None  # bias, gain; stuck (None: the value at the start)
    limits: tuple[float, float] = (-math.inf, math.inf)  # saturation
    rate: float = math.inf  # rate_limit, units/s
    tau: float = 1.0  # lag, s
    sigma: float = 0.0  # noise, standard deviation
    rate_hz: float = 1.0  # reduced_rate


@dataclass(frozen=True)
class Event:
    """A scheduled change of one signal from time t: set, bias, gain (for `duration`) or ramp."""

    index: int
    t: float
    group: str  # actuators | state | parameters
    signal: str  # the signal's name in its group
    action: str
    value: float
    duration: float = math.inf
    var: str = ""  # the FMU variable, for parameters: what the loop sets

    @property
    def end(self) -> float:
        """End of the window; a ramp holds its value to the end of the run."""
        return math.inf if self.action == "ramp" else self.t + self.duration


@dataclass(frozen=True)
class Transition:
    """A window opening or closing, for the loop to log as an event."""

    t: float
    kind: str  # fault_start | fault_end
    message: str
    details: dict = field(default_factory=dict)


def noise_rng(seed: int, signal: str, index: int) -> np.random.Generator:
    """The noise generator of one fault: its own stream, so other faults never shift it.

    Seeded from (scenario seed, CRC-32 of the signal name in UTF-8, index in sensor_faults);
    CRC-32 rather than hash(), which Python randomises per process.
    """
    import numpy as np  # here, not at the top: the scenario loader imports this module
    # before `hilbench run` forks its worker, and the controller starts only after that

    words = [int(seed), zlib.crc32(signal.encode("utf-8")), int(index)]
    return np.random.default_rng(np.random.SeedSequence(words))


class _Stage:
    """One fault or event in a signal's chain, with the little state it keeps between calls."""

    def __init__(self, spec: Fault | Event, seed: int) -> None:
        self.spec = spec
        if isinstance(spec, Fault):
            self.op, self.start, self.end = spec.kind, spec.start, spec.end
        else:
            self.op, self.start, self.end = spec.action, spec.t, spec.end
        fn = getattr(self, f"_{self.op}", None)
        if fn is None:
            raise ValueError(f"unknown fault kind or event action {self.op!r}")
        self._fn: StageFn = fn
        self.rng = noise_rng(seed, spec.signal, spec.index) if self.op == "noise" else None
        self.active = False
        self.prev: float | None = None  # last output (the input while inactive)
        self.held: float | None = None  # stuck value, ramp start value
        self.t_update: float | None = None  # reduced_rate: time of the last update

    def apply(self, t: float, x: float, dt: float) -> float:
        if not self.start - EPS <= t < self.end - EPS:
            if self.active:  # leaving the window: back to nominal, state reset
                self.active, self.held, self.t_update = False, None, None
            self.prev = x
            return x
        first = not self.active
        self.active = True
        y = self._fn(t, x, dt, first)
        self.prev = y
        return y

    @property
    def fault(self) -> Fault:
        """The spec of a fault stage (saturation, rate_limit, stuck, lag, noise, ...)."""
        if not isinstance(self.spec, Fault):
            raise TypeError(f"{self.op!r} is a fault kind; an event has none of its fields")
        return self.spec

    @property
    def event(self) -> Event:
        """The spec of an event stage (set, ramp)."""
        if not isinstance(self.spec, Event):
            raise TypeError(f"{self.op!r} is an event action; a fault has none of its fields")
        return self.spec

    @property
    def value(self) -> float:
        """The bias, gain or set value (a fault's is optional only for stuck)."""
        if self.spec.value is None:
            raise ValueError(f"{self.op!r} needs a value")
        return self.spec.value

    # one method per kind / action: (t, input, dt, first call in the window) -> output

    def _saturation(self, t: float, x: float, dt: float, first: bool) -> float:
        lo, hi = self.fault.limits
        return min(max(x, lo), hi)

    def _rate_limit(self, t: float, x: float, dt: float, first: bool) -> float:
        if self.prev is None:
            return x
        step = self.fault.rate * dt
        return min(max(x, self.prev - step), self.prev + step)

    def _bias(self, t: float, x: float, dt: float, first: bool) -> float:
        return x + self.value

    def _gain(self, t: float, x: float, dt: float, first: bool) -> float:
        return x * self.value

    def _set(self, t: float, x: float, dt: float, first: bool) -> float:
        return self.value

    def _stuck(self, t: float, x: float, dt: float, first: bool) -> float:
        if first or self.held is None:  # held is None exactly on the first call
            self.held = x if self.fault.value is None else self.fault.value
        return self.held

    def _lag(self, t: float, x: float, dt: float, first: bool) -> float:
        """Exact for an input held over the step: y += (1 - exp(-dt/tau)) (u - y)."""
        y = x if self.prev is None else self.prev
        return y + (1.0 - math.exp(-dt / self.fault.tau)) * (x - y)

    def _noise(self, t: float, x: float, dt: float, first: bool) -> float:
        if self.rng is None:  # made in __init__ for every noise stage
            raise RuntimeError("a noise stage without its generator")
        return x + float(self.rng.normal(0.0, self.fault.sigma))

    def _dropout(self, t: float, x: float, dt: float, first: bool) -> float:
        return x if self.prev is None else self.prev

    def _reduced_rate(self, t: float, x: float, dt: float, first: bool) -> float:
        # prev is the last update's output once t_update is set
        if (self.t_update is None or self.prev is None
                or t - self.t_update >= 1.0 / self.fault.rate_hz - EPS):
            self.t_update = t
            return x
        return self.prev

    def _ramp(self, t: float, x: float, dt: float, first: bool) -> float:
        if first or self.held is None:  # held is None exactly on the first call
            self.held = x
        frac = min(max((t - self.start) / self.event.duration, 0.0), 1.0)
        return self.held + (self.event.value - self.held) * frac


class FaultSet:
    """Every fault and event of one run, as one chain of stages per signal.

    Per signal: faults in declaration order, then events in declaration order. One FaultSet
    per run: the stateful stages (rate limit, lag, holds, noise streams) carry over calls.
    """

    def __init__(self, faults: Iterable[Fault] = (), events: Iterable[Event] = (),
                 seed: int = 0) -> None:
        self.faults = tuple(faults)
        self.events = tuple(events)
        self.seed = seed
        self._chains: dict[str, dict[str, list[_Stage]]] = {g: {} for g in EVENT_GROUPS}
        for f in self.faults:
            group = "actuators" if f.source == "actuator_faults" else "state"
            self._chains[group].setdefault(f.signal, []).append(_Stage(f, seed))
        for e in self.events:
            name = e.var if e.group == "parameters" else e.signal
            self._chains[e.group].setdefault(name, []).append(_Stage(e, seed))
        self._param_last: dict[str, float] = {}
        self._schedule = _schedule(self.faults, self.events)
        self._next = 0

    def __bool__(self) -> bool:
        return bool(self.faults or self.events)

    @property
    def parameter_vars(self) -> list[str]:
        """The FMU variables events change: the loop needs their start values."""
        return list(self._chains["parameters"])

    def actuators(self, t: float, values: Mapping[str, float], dt: float) -> dict[str, float]:
        """Actuator signal name -> value, after the binding's scale and limits; once per step."""
        return _run(self._chains["actuators"], t, values, dt)

    def sensors(self, t: float, values: Mapping[str, float]) -> dict[str, float]:
        """State signal name -> published value; once per sample."""
        return _run(self._chains["state"], t, values, 0.0)

    def parameters(self, t: float, start: Mapping[str, float]) -> dict[str, float]:
        """FMU variable -> value for the parameters that change at this step; once per step.

        `start` holds each variable's start value (scenario or model description); a window's
        end sets the start value back.
        """
        out = {}
        for var, chain in self._chains["parameters"].items():
            if var not in start:
                raise KeyError(f"no start value for the parameter {var!r}: pass one for "
                               "every FaultSet.parameter_vars")
            x = base = float(start[var])
            for stage in chain:
                x = stage.apply(t, x, 0.0)
            if x != self._param_last.get(var, base):
                out[var] = self._param_last[var] = x
        return out

    def transitions(self, t: float) -> list[Transition]:
        """Window starts and ends due by t that were not reported by an earlier call."""
        due = []
        while self._next < len(self._schedule) and self._schedule[self._next].t <= t + EPS:
            due.append(self._schedule[self._next])
            self._next += 1
        return due


def _run(chains: dict[str, list[_Stage]], t: float, values: Mapping[str, float],
         dt: float) -> dict[str, float]:
    out = dict(values)
    for name, chain in chains.items():
        if name in out:
            x = float(out[name])
            for stage in chain:
                x = stage.apply(t, x, dt)
            out[name] = x
    return out


def _schedule(faults: tuple[Fault, ...], events: tuple[Event, ...]) -> list[Transition]:
    """Every start and (finite) end, in time order; at equal times ends come first."""
    entries: list[tuple[tuple, Transition]] = []
    for order, f in enumerate(faults):
        name = f"{f.source}[{f.index}]"
        details = {"source": f.source, "index": f.index, "signal": f.signal, "kind": f.kind}
        entries.append(((f.start, 1, order), Transition(
            f.start, "fault_start", f"{name}: {f.kind} on {f.signal} starts", details)))
        if math.isfinite(f.end):
            entries.append(((f.end, 0, order), Transition(
                f.end, "fault_end", f"{name}: {f.kind} on {f.signal} ends, back to nominal",
                dict(details))))
    for order, e in enumerate(events, start=len(faults)):
        name, sig = f"events[{e.index}]", f"{e.group}.{e.signal}"
        details = {"source": "events", "index": e.index, "signal": sig, "kind": e.action,
                   "value": e.value}
        entries.append(((e.t, 1, order), Transition(
            e.t, "fault_start", f"{name}: {e.action} {e.value:g} on {sig} starts", details)))
        t_end = e.t + e.duration
        if math.isfinite(t_end):
            text = (f"reached {e.value:g}, holding" if e.action == "ramp"
                    else "ends, back to nominal")
            entries.append(((t_end, 0, order), Transition(
                t_end, "fault_end", f"{name}: {e.action} on {sig} {text}", dict(details))))
    return [tr for _, tr in sorted(entries, key=lambda item: item[0])]
