"""Run metrics computed from the log the run wrote, so a number in result.json can always be
recomputed from log.mcap alone."""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from testbench.log import schemas as ls
from testbench.log.reader import read_log
from testbench.results.tracking import TELEMETRY, build_series, telemetry_names, tracking_metrics

__all__ = ["METRIC_TOPICS", "TELEMETRY", "compute_metrics", "event_series", "metrics_from",
           "new_collector", "wanted_topic"]

# Telemetry the control block reads (the contract, docs/hovercraft_etmpc.md): per sample
# `event` (0/1), `horizon`, `step_ms` (the controller's whole step); `solve_ms` only when it
# solved. A controller that sends no `event` solved at every sample it sent `solve_ms` for.
EVENT_TELEMETRY = ("event", "horizon", "step_ms", "solve_ms")


def _pcts(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p99": None, "max": None}
    a = np.asarray(values, dtype=float)
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max())}


# the topics `_Collected.add` reads (and every link topic): the rest of a log (Foxglove
# views, applied inputs) is not needed for the metrics
METRIC_TOPICS = frozenset((ls.TOPIC_PLANT_STATE, ls.TOPIC_PLANT_INPUTS,
                           ls.TOPIC_CONTROLLER_TELEMETRY, ls.TOPIC_STEP_TIMING, ls.TOPIC_EVENTS))


def wanted_topic(topic: str) -> bool:
    """Whether the metrics read this topic."""
    return topic in METRIC_TOPICS or topic.startswith(ls.LINK_TOPIC_PREFIX)


class _Collected:
    def __init__(self, telemetry: Collection[str] = ()) -> None:
        self.t: list[float] = []
        self.state: list[dict] = []
        self.inputs: list[dict] = []
        self.solve_ms: list[float] = []
        # reported reference values (ref_<axis>, and what [reference.signals] names):
        # name -> sample time -> value
        self.telemetry: dict[str, dict[float, float]] = {n: {} for n in telemetry}
        self.steps: list[dict] = []
        self.fates: dict[str, dict[str, int]] = {}
        self.sent: dict[str, int] = {}
        self.samples: set = set()
        self.events: dict[str, int] = {}  # event kind -> how many
        self.per_sample: dict[str, dict[float, float]] = {n: {} for n in EVENT_TELEMETRY}

    def add(self, m) -> None:
        d = m.data
        if m.topic == ls.TOPIC_PLANT_STATE:
            self.t.append(d["t"])
            self.state.append(d["signals"])
        elif m.topic == ls.TOPIC_PLANT_INPUTS:
            self.inputs.append(d)
        elif m.topic == ls.TOPIC_CONTROLLER_TELEMETRY:
            if d["name"] == "solve_ms":
                self.solve_ms.append(d["value"])
            if d["name"] in self.per_sample and d["value"] is not None:
                self.per_sample[d["name"]].setdefault(d["sample_t"], d["value"])
            if d["value"] is not None and (d["name"].startswith("ref_")
                                           or d["name"] in self.telemetry):
                self.telemetry.setdefault(d["name"], {})[d["sample_t"]] = d["value"]
        elif m.topic == ls.TOPIC_STEP_TIMING:
            self.steps.append(d)
        elif m.topic == ls.TOPIC_EVENTS:
            self.events[d["kind"]] = self.events.get(d["kind"], 0) + 1
        elif m.topic.startswith(ls.LINK_TOPIC_PREFIX):
            self._frame(d)

    def _frame(self, d: dict) -> None:
        """Frames by fate (the impairment's own record: what result.json reports as sent,
        delivered and dropped; the audit finds these independently from seq numbers)."""
        direction = d["direction"]
        f = self.fates.setdefault(direction, {})
        fate = d["fate"]
        if fate == "corrupted" and "bus CRC" not in d.get("reason", ""):
            fate = "corrupted_delivered"  # reached the receiver, whose decoder rejected it
        f[fate] = f.get(fate, 0) + 1
        if d.get("copy", 0) == 0 and d.get("frame_id", 0) >= 0:  # not control traffic
            self.sent[direction] = self.sent.get(direction, 0) + 1
        if direction == "to_controller" and d.get("copy", 0) == 0 and "sample_t" in d:
            self.samples.add(round(d["sample_t"] * 1e6))  # the port marked it a sample


def compute_metrics(log_path: Path, reference, period: float, clock: str,
                    actuator_limits: dict[str, tuple[float, float]],
                    realtime_factor: float = 1.0, tracking: Any = None) -> dict:
    """Tracking against `reference` (an object with .at(t) -> [x, y, psi], or TELEMETRY)
    and the scenario's `[reference.signals]` (`tracking`), control effort, timing;
    `actuator_limits` tells when an input counts as saturated."""
    return metrics_from(read_log(log_path), reference, period, clock, actuator_limits,
                        realtime_factor, tracking)


def new_collector(tracking: Any = None) -> _Collected:
    """What `metrics_from` gathers from the messages, to be given them a few at a time while
    the run goes (`testbench.results.handover.MessageTap.advance`) and the rest after."""
    return _Collected(telemetry_names(tracking))


def metrics_from(messages: Iterable[Any], reference, period: float, clock: str,
                 actuator_limits: dict[str, tuple[float, float]],
                 realtime_factor: float = 1.0, tracking: Any = None,
                 collected: _Collected | None = None) -> dict:
    """`compute_metrics` over messages already decoded (objects with `topic` and `data`, in
    the log's order): the log read back, or what the run handed over as it wrote them
    (testbench.results.handover), so both give the same numbers. `collected`: a
    `new_collector(tracking)` given the log's first messages already (`messages` the rest)."""
    c = collected if collected is not None else _Collected(telemetry_names(tracking))
    for m in messages:
        c.add(m)
    return {"tracking": _tracking(c, reference, tracking), "control": _control(c, actuator_limits),
            "timing": _timing(c, period, clock, realtime_factor),
            "controller": _controller(c)}


# the loop's events (testbench.running.loop) that mean the controller left the run
DEATH_EVENTS = ("controller_died", "controller_kill")
STALL_EVENTS = ("controller_stall",)


def _controller(c: _Collected) -> dict[str, int]:
    """Whether the controller took part, for the built-in criteria: the samples a command of
    its own was applied for (a failsafe's input is not one), its deaths (exit seen, or killed
    by a scheduled fault) and its stalls (no answer within controller.response_timeout)."""
    applied = {round(d["sample_t"] * 1e6) for d in c.inputs
               if d.get("source", "controller") == "controller"}
    return {"commands_applied": len(applied),
            "deaths": sum(c.events.get(k, 0) for k in DEATH_EVENTS),
            "stalls": sum(c.events.get(k, 0) for k in STALL_EVENTS)}


def _tracking(c: _Collected, reference, tracking: Any = None) -> dict:
    """Errors of the plant state against the scenario's reference (at every plant step), or
    against the reference the controller reported for each sample (`ref_<axis>` telemetry,
    at the sample times), which is how a receding trajectory is judged; and of each signal
    `[reference.signals]` maps (testbench.results.tracking). Position errors combine the
    axes at the times all of them are known."""
    if (reference is None and not (tracking and tracking.signals)) or not c.t:
        return {}
    return tracking_metrics(build_series(c.t, c.state, c.telemetry, reference, tracking))


def _control(c: _Collected, limits: dict[str, tuple[float, float]]) -> dict:
    if not c.inputs:
        return {"effort": {}, "saturation_fraction": None, "commands": 0}
    names = sorted({n for d in c.inputs for n in d["signals"]})  # a command may be partial
    effort = {n: float(np.mean([v ** 2 for d in c.inputs
                                if (v := d["signals"].get(n)) is not None]))
              for n in names}
    saturated = 0
    for d in c.inputs:
        for n, v in d["signals"].items():
            if v is None:  # not finite when logged
                continue
            lo, hi = limits.get(n, (-math.inf, math.inf))
            span = 1e-6 * max(1.0, abs(hi - lo) if math.isfinite(hi - lo) else 1.0)
            if v <= lo + span or v >= hi - span:
                saturated += 1
                break
    return {"effort": effort, "saturation_fraction": saturated / len(c.inputs),
            "commands": len(c.inputs), **_events(c)}


def _stats3(values: list[float], keys: tuple[str, str, str]) -> dict[str, float | None]:
    if not values:
        return dict.fromkeys(keys)
    a = np.asarray(values, dtype=float)
    first = float(np.mean(a)) if keys[0] == "mean" else float(np.percentile(a, 50))
    return {keys[0]: first, keys[1]: float(a.min()), keys[2]: float(a.max())}


def _events(c: _Collected) -> dict:
    """How often the controller solved (the event-triggered NMPC's `event` telemetry; every
    `solve_ms` sample otherwise), what solving and stepping cost in total (the paper's "cost
    time" is `solve_total_s`), the horizon it used and the time between events."""
    ps = c.per_sample
    flags = ps["event"] if ps["event"] else dict.fromkeys(ps["solve_ms"], 1.0)
    times = sorted(t for t, v in flags.items() if v >= 0.5)
    gaps = [round(b - a, 9) for a, b in zip(times, times[1:], strict=False)]
    return {"events": len(times),
            "event_ratio": len(times) / len(flags) if flags else None,
            "solve_total_s": sum(ps["solve_ms"].values()) / 1e3 if ps["solve_ms"] else None,
            "step_total_s": sum(ps["step_ms"].values()) / 1e3 if ps["step_ms"] else None,
            "horizon": _stats3(list(ps["horizon"].values()), ("mean", "min", "max")),
            "inter_event_s": _stats3(gaps, ("p50", "min", "max"))}


def _timing(c: _Collected, period: float, clock: str, factor: float = 1.0) -> dict:
    """Latency in the clock's own time base: wall time in realtime, simulated time in
    lockstep (where the wall-clock answer time is reported beside it). Jitter is the change
    of latency from one answered sample to the next. A sample misses its deadline when no
    command answering it is applied within one period of simulated time (in realtime the
    wall latency times the realtime factor)."""
    answers = [d for d in c.inputs if d.get("source", "controller") == "controller"]
    first: dict[float, dict] = {}
    for d in answers:  # a command in parts: its first part decides when it was applied
        first.setdefault(d["sample_t"], d)
    latency_wall = [d["latency_wall_ms"] for d in first.values()]
    if clock == "realtime":
        latency = latency_wall
        sim_latency = [lat * factor for lat in latency_wall]
    else:
        # simulated times are k h: round off the float noise (to the ns) before differencing
        latency = sim_latency = [round((d["t"] - d["sample_t"]) * 1e3, 6)
                                 for d in first.values()]
    jitter = [abs(b - a) for a, b in zip(latency, latency[1:], strict=False)]
    overruns = sum(1 for st in c.steps if st.get("overrun"))
    late = [st["lateness_ms"] for st in c.steps] if clock == "realtime" else []
    on_time = sum(1 for lat in sim_latency if lat <= period * 1e3 + 1e-6)
    # a sample the controller said it holds (send-on-event, lockstep) is answered on time
    on_time += c.events.get("sample_held", 0)
    samples = max(len(c.samples), len(first))
    frames = {direction: {"sent": c.sent.get(direction, 0),
                          "delivered": f.get("delivered", 0) + f.get("duplicated", 0)
                          + f.get("corrupted_delivered", 0),
                          "dropped": f.get("dropped", 0), "duplicated": f.get("duplicated", 0),
                          "corrupted": f.get("corrupted", 0) + f.get("corrupted_delivered", 0),
                          "rejected_by_bus": f.get("corrupted", 0)}
              for direction, f in c.fates.items()}
    total = {k: sum(f[k] for f in frames.values()) for k in ("sent", "delivered", "dropped")}
    return {
        "latency_ms": _pcts(latency), "latency_wall_ms": _pcts(latency_wall),
        "jitter_ms": _pcts(jitter), "solve_ms": _pcts(c.solve_ms),
        "samples": samples, "deadline_misses": samples - on_time,
        "deadline_miss_ratio": (samples - on_time) / samples if samples else None,
        "overruns": overruns, "overrun_ratio": overruns / len(c.steps) if c.steps else None,
        "step_lateness_ms": _pcts(late),
        "frames": {**total, **frames},
    }


def event_series(log_path: Path) -> dict[str, np.ndarray]:
    """The horizon at each sample and the time since the previous event at each event (the
    hovercraft paper's Figs. 9-10), from the `event`/`horizon` telemetry (every `solve_ms`
    sample an event without it); empty arrays when the log has neither."""
    c = _Collected()
    for m in read_log(log_path, (ls.TOPIC_CONTROLLER_TELEMETRY,)):
        c.add(m)
    ps = c.per_sample
    flags = ps["event"] if ps["event"] else dict.fromkeys(ps["solve_ms"], 1.0)
    times = np.array(sorted(t for t, v in flags.items() if v >= 0.5))
    th = sorted(ps["horizon"].items())
    return {"horizon_t": np.array([t for t, _ in th]), "horizon": np.array([h for _, h in th]),
            "event_t": times[1:], "inter_event_s": np.diff(times) if times.size else times}
