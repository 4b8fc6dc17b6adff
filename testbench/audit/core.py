"""Timing audit of a run from its MCAP log alone (``hilbench audit``), in one streaming pass.

Why from the log alone: a number the audit reports can be checked by anyone holding the file,
and the audit of a killed or damaged run reports what could be read (``ReadSummary``).

Definitions (``docs/audit.md`` has the long form):

- Channel: each topic, and each link direction per ``msg_type``. Link channels hold only the
  records that were delivered (``deliver_t`` not null), i.e. what the receiver saw. Rate =
  (count - 1) / (last - first log time). Inter-arrival = differences of consecutive log times
  (simulation time) and of publish times (wall); nominal = their median; jitter =
  |inter-arrival - nominal|. Percentiles p50/p95/p99/max are exact (numpy over the float
  arrays of times; nothing else is kept per message).
- Link quality, per direction, from the delivered bytes only, by the run's transport's
  detector (``hil/transports/<name>/audit.py``; the run metadata names the transport).
  ``fate``, ``reason``, ``frame_id`` and ``copy`` are never read (they are the truth tests
  check against); the one exception is the legacy ``fate == "sent"`` of logs written before
  per-delivery records, read as delivered at send time.
- Samples: the link records the plant port marked with ``sample_t`` (the frame the controller
  answers), on to_controller, dropped ones included.
- Latency sample -> applied command, from ``/plant/inputs``: sim = t - sample_t; wall =
  applied ``wall_s`` - ``send_wall_s`` of the sample frame with that ``sample_t``.
- Deadline (``samples.py``): a sample misses if its command was applied later than sample_t
  + controller_period, or never.
- Realtime: ``/timing/step`` overruns and lateness; real-time factor over windows of W s of
  simulation time = (sim span) / (wall span) of the steps in each window.
- Failsafe activations (``events.py``): ``failsafe_on`` events; each lasts until the next
  ``failsafe_off`` (or the end of the log, marked open).
"""

from __future__ import annotations

import json
import math
import tomllib
from array import array
from binascii import a2b_base64
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson

from hil import transports
from hil.errors import HilError
from testbench.audit.batch import _LinkFeed, feed_batch
from testbench.audit.events import event_counts, failsafe, fault_windows
from testbench.audit.samples import SampleDeadlines
from testbench.audit.stats import Times, finite, jitter_series, pct, rtf_series
from testbench.audit.steps import step_one
from testbench.log import schemas as ls
from testbench.log.reader import MAGIC, RawBatch, ReadSummary, raw_batches, read_attachments

if TYPE_CHECKING:
    from hil.transports.base import Detector

RTF_WINDOWS_S = (1.0, 10.0)


class AuditInputError(HilError):
    """The file cannot be audited at all (missing, not MCAP): one line, exit code 2."""


# --- which detector reads the link -----------------------------------------------------------


def run_transport(run: dict[str, Any], attachments: dict[str, bytes]) -> str:
    """The run's transport: the run metadata says; a log written before it did is a CAN run
    when it carries a DBC, else a MAVLink one."""
    name = run.get("transport")
    if name:
        return str(name)
    return "can" if any(n.endswith(".dbc") for n in attachments) else "mavlink"


def _detector_factory(transport_name: str,
                      attachments: dict[str, bytes]) -> Callable[[], Detector]:
    """A factory of the transport's audit detectors (one per link direction)."""
    return transports.get(transport_name).detector(attachments)


def _detectors_for(path: Path, run: dict[str, Any],
                   attachments: dict[str, bytes]) -> tuple[Callable[[], Detector], bool]:
    """The detector factory of the log's transport, and whether its link records predate
    ``sample_t`` (no transport in the run metadata: the same change added both)."""
    name = run_transport(run, attachments)
    try:
        factory = _detector_factory(name, attachments)
    except (KeyError, ImportError) as e:
        raise AuditInputError(f"audit: {path}: no audit for transport {name!r}") from e
    return factory, "transport" not in run


# --- the pass -------------------------------------------------------------------------------


@dataclass
class Audit:
    """The report (JSON-able) and the time series the plots need."""

    report: dict[str, Any]
    series: dict[str, Any]


def _loads(data: bytes) -> Any:
    """JSON from a record: orjson (fast); what it refuses (NaN, huge ints) the way the
    standard library reads it, so the audit sees the same values either way."""
    try:
        return orjson.loads(data)
    except orjson.JSONDecodeError:
        return json.loads(data)


_DECODED = frozenset((ls.TOPIC_PLANT_INPUTS, ls.TOPIC_CONTROLLER_TELEMETRY, ls.TOPIC_EVENTS))

DetectorChoice = Callable[[], tuple[Callable[[], "Detector"], bool]]


class _Pass:
    """State of the one streaming pass over the log."""

    def __init__(self, period: float | None, choose_detectors: DetectorChoice,
                 reference: bool = False) -> None:
        self.reference = reference  # the slow decoders the fast ones are checked against
        self.loads: Callable[[bytes], Any] = json.loads if reference else _loads
        # asked at the first link record, when the run metadata has been read
        self.choose_detectors = choose_detectors
        self.new_detector: Callable[[], Detector] | None = None
        self.spare: Detector | None = None  # never fed: empty reports, legacy sample marks
        self.legacy_mark: Callable[[dict], float | None] | None = None
        self.times: dict[str, Times] = {}
        self.link_types: dict[str, dict[str, Times]] = {}
        self.sample_times: dict[str, Times] = {}  # topic -> delivered sample frames
        self.detectors: dict[str, Detector] = {}
        self.undelivered: dict[str, int] = {}
        self.refused: dict[str, dict[str, int]] = {}  # topic -> reason -> frames the bus refused
        self.ages: dict[str, array] = {}  # topic -> sample age at delivery, ms
        self.samples = SampleDeadlines(period)
        self.f = {k: array("d") for k in ("lat_t", "lat_sim", "lat_wall", "lat_loop", "solve",
                                          "solve_t", "iters", "late_ms", "step_ms")}
        self.unmatched = self.failsafe_inputs = 0
        self.overruns = self.steps = self.status_nonzero = 0
        self.telemetry: dict[str, int] = {}
        self.rx: dict[str, float] = {}
        self.events: list[dict[str, Any]] = []
        self.bad_json = 0
        self.link_feeds: dict[str, _LinkFeed] = {}  # the fast way's per-direction handlers

    def feed(self, topic: str, log_ns: int, pub_ns: int, data: bytes) -> None:
        tm = self.times.get(topic)
        if tm is None:
            tm = self.times[topic] = Times()
        if topic == ls.TOPIC_PLANT_STATE:
            tm.add(log_ns, pub_ns)
        elif topic == ls.TOPIC_STEP_TIMING:
            tm.add(log_ns, pub_ns)
            self._step(data)
        elif topic.startswith(ls.LINK_TOPIC_PREFIX):
            self._link(topic, tm, log_ns, pub_ns, data)
        else:
            tm.add(log_ns, pub_ns)
            if topic not in _DECODED:
                return
            d = self._object(data)
            if d is None:
                return
            if topic == ls.TOPIC_PLANT_INPUTS:
                self._inputs(d)
            elif topic == ls.TOPIC_CONTROLLER_TELEMETRY:
                self._telemetry(d)
            elif topic == ls.TOPIC_EVENTS:
                self.events.append({"kind": d.get("kind", ""), "t": d.get("t", log_ns / 1e9),
                                    "message": d.get("message", ""),
                                    "details": d.get("details") or {}})

    def _step(self, data: bytes) -> None:
        self.steps += 1
        overrun, late, wall = step_one(data)
        self.overruns += overrun
        self.f["late_ms"].append(late)
        self.f["step_ms"].append(wall)

    def _times(self, topic: str, tm: Times, log_ns: int, pub_ns: int, d: dict[str, Any],
               is_sample: bool) -> None:
        """Arrival times of a delivered frame: the direction's, its type's, its samples'."""
        tm.log.append(log_ns)
        tm.pub.append(pub_ns)
        by_type = self.link_types.get(topic)
        if by_type is None:
            by_type = self.link_types[topic] = {}
        kind = d.get("msg_type", "?")
        if type(kind) is not str:
            kind = "?"
        mt = by_type.get(kind)
        if mt is None:
            mt = by_type[kind] = Times()
        mt.log.append(log_ns)
        mt.pub.append(pub_ns)
        if is_sample:
            st = self.sample_times.get(topic)
            if st is None:
                st = self.sample_times[topic] = Times()
            st.log.append(log_ns)
            st.pub.append(pub_ns)

    def _refused(self, topic: str, d: dict[str, Any]) -> None:
        """A frame the receiving bus refused (foreign sender, malformed): by reason."""
        by = self.refused.setdefault(topic, {})
        kind = str(d.get("reason", "")).partition(":")[0] or "unknown"
        by[kind] = by.get(kind, 0) + 1

    def _object(self, data: bytes) -> dict[str, Any] | None:
        """A payload's JSON object; None, counted as undecodable, for broken JSON or JSON
        that is not an object (another writer's or a damaged log: no traceback)."""
        try:
            d = self.loads(data)
        except ValueError:
            d = None
        if type(d) is not dict:
            self.bad_json += 1
            return None
        return d

    def _link(self, topic: str, tm: Times, log_ns: int, pub_ns: int, data: bytes) -> None:
        d = self._object(data)
        if d is None:
            return
        new_detector = self.new_detector
        if new_detector is None:
            new_detector = self._choose_detectors()
        if self.legacy_mark is None:  # as _sample_t, inline (once per link record)
            v = d.get("sample_t")
            sample_t = float(v) if isinstance(v, int | float) else None
        else:
            sample_t = self.legacy_mark(d)
        if sample_t is not None and topic.endswith("/to_controller") and d.get("copy", 0) == 0:
            self.samples.sample(int(round(sample_t * 1e6)), d.get("send_t", log_ns / 1e9),
                                d.get("send_wall_s", 0.0))
        if d.get("fate") == "rejected":
            self._refused(topic, d)
            return
        deliver_t = d.get("deliver_t")
        if deliver_t is None and d.get("fate") == "sent":  # legacy: no impairment layer
            deliver_t = d.get("send_t")
        if not isinstance(deliver_t, int | float):  # missing (dropped) or not a time
            self.undelivered[topic] = self.undelivered.get(topic, 0) + 1
            return
        self._times(topic, tm, log_ns, pub_ns, d, sample_t is not None)
        det = self.detectors.get(topic)
        if det is None:
            det = self.detectors[topic] = new_detector()
            if self.reference and hasattr(det, "fast"):
                det.fast = False
        try:
            raw = a2b_base64(d.get("raw") or "")
        except (ValueError, TypeError):
            raw = b""
        sampled = det.feed(deliver_t, raw, d)
        if sampled is not None:  # the sample's own timestamp says when it was taken
            self.ages.setdefault(topic, array("d")).append((deliver_t - sampled) * 1e3)

    def _choose_detectors(self) -> Callable[[], Detector]:
        new_detector, legacy = self.choose_detectors()
        self.new_detector = new_detector
        self.spare = new_detector()
        if legacy:  # records without sample_t: the transport may know its sample marker
            self.legacy_mark = getattr(self.spare, "legacy_sample_t", None)
        return new_detector

    def _sample_t(self, d: dict[str, Any]) -> float | None:
        """The sample time (s) of a frame the plant port marked as a sample, else None."""
        if self.legacy_mark is not None:
            return self.legacy_mark(d)
        v = d.get("sample_t")
        return float(v) if isinstance(v, int | float) else None

    def _inputs(self, d: dict[str, Any]) -> None:
        if d.get("source", "controller") != "controller":
            self.failsafe_inputs += 1
            return
        t, sample_t = d.get("t"), d.get("sample_t")
        if t is None or sample_t is None:
            return
        f = self.f
        f["lat_t"].append(t)
        f["lat_sim"].append((t - sample_t) * 1e3)
        f["lat_loop"].append(_float(d.get("latency_wall_ms")))
        send_wall = self.samples.applied(int(round(sample_t * 1e6)), t, sample_t)
        if send_wall is None:
            self.unmatched += 1
            f["lat_wall"].append(math.nan)
        else:
            f["lat_wall"].append((_float(d.get("wall_s")) - send_wall) * 1e3)

    def _telemetry(self, d: dict[str, Any]) -> None:
        name, value = d.get("name", ""), _float(d.get("value"))
        self.telemetry[name] = self.telemetry.get(name, 0) + 1
        if name == "solve_ms":
            self.f["solve"].append(value)
            self.f["solve_t"].append(_float(d.get("t")))
        elif name == "iters":
            self.f["iters"].append(value)
        elif name == "status":
            self.status_nonzero += value != 0
        elif name in ("rx_frames", "rx_errors"):
            self.rx[name] = value


def _float(v: Any) -> float:
    return float(v) if isinstance(v, (int, float)) else math.nan


def check_mcap(path: Path) -> None:
    """Refuse, with one line, what cannot be a run log."""
    if not path.is_file():
        raise AuditInputError(f"audit: {path}: no such file")
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        raise AuditInputError(f"audit: {path} is not an MCAP log (no MCAP magic at its start)")


def audit_log(path: Path | str, rtf_windows: tuple[float, ...] = RTF_WINDOWS_S,
              reference: bool = False) -> Audit:
    """Audit one log in one streaming pass (memory: a few float arrays of times).

    `reference`: decode with the standard library's json and the transport's full parser
    on every frame (slow; kept so tests can show the fast decoders report the same)."""
    path = Path(path)
    check_mcap(path)
    summary = ReadSummary()
    attachments = read_attachments(path)
    scenario = _scenario(attachments.get(ls.ATTACHMENT_SCENARIO))
    # metadata comes before the first chunk in a run log; take the period from the scenario
    p = _Pass(_period(scenario), lambda: _detectors_for(
        path, summary.metadata.get(ls.METADATA_RUN, {}), attachments), reference)
    deadlines = p.samples
    for batch in raw_batches(path, summary):
        # the metadata is read between chunks: the same for every message of a batch
        if deadlines.period is None and summary.metadata.get(ls.METADATA_RUN):
            deadlines.use_period(_float_or_none(
                summary.metadata[ls.METADATA_RUN].get("controller_period")))
        _feed_batch(p, batch)
    return _build(p, summary, scenario, rtf_windows)


def _feed_batch(p: _Pass, batch: RawBatch) -> None:
    """One chunk's messages: the fast way (``batch.feed_batch``), or in reference mode
    message by message through ``_Pass.feed``, the way the fast one must agree with."""
    if not p.reference:
        feed_batch(p, batch)
        return
    for topic, _, log_ns, pub_ns, _, data in batch.rows():
        p.feed(topic, log_ns, pub_ns, data)


def _scenario(text: bytes | None) -> dict[str, Any]:
    if not text:
        return {}
    try:
        return tomllib.loads(text.decode(errors="replace"))
    except tomllib.TOMLDecodeError:
        return {}


def _period(scenario: dict[str, Any]) -> float | None:
    v = (scenario.get("controller") or {}).get("period")
    return float(v) if isinstance(v, (int, float)) and v > 0 else None


def _float_or_none(v: Any) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) and f > 0 else None


# --- from the pass to the report ------------------------------------------------------------


def _build(p: _Pass, summary: ReadSummary, scenario: dict[str, Any],
           rtf_windows: tuple[float, ...]) -> Audit:
    ends = [tm.log[-1] for tm in p.times.values() if len(tm.log)]
    last_t = max(ends) / 1e9 if ends else 0.0
    pending = p.samples.finish(last_t)
    f = {k: np.frombuffer(v, dtype=float) if len(v) else np.zeros(0) for k, v in p.f.items()}
    series: dict[str, Any] = {"latency_t": f["lat_t"], "latency_sim_ms": f["lat_sim"],
                              "latency_wall_ms": f["lat_wall"], "solve_t": f["solve_t"],
                              "solve_ms": f["solve"], "jitter": {}, "rtf": {}, "link": {}}
    channels = {topic: tm.stats() for topic, tm in sorted(p.times.items()) if len(tm.log)}
    for topic in (ls.TOPIC_PLANT_INPUTS,):
        if topic in p.times and len(p.times[topic].log) > 2:
            series["jitter"][topic] = jitter_series(p.times[topic])
    link = _link_report(p, series)
    windows = fault_windows(scenario, p.events, last_t)
    fs = failsafe(p.events, last_t)
    loop_misses = sum(1 for e in p.events if e["kind"] == "deadline_miss")
    report = {
        "log": {"path": summary.path, "file_size": summary.file_size, "closed": summary.closed,
                "truncated": summary.truncated, "skipped": list(summary.skipped),
                "chunks": summary.chunks, "messages": summary.message_count,
                "undecodable_json": p.bad_json},
        "run": dict(summary.metadata.get(ls.METADATA_RUN, {})),
        "sim_span_s": [summary.first_log_time_s, last_t],
        "channels": channels,
        "link": link,
        "latency": {"sim_ms": pct(f["lat_sim"]), "wall_ms": pct(finite(f["lat_wall"])),
                    "loop_wall_ms": pct(finite(f["lat_loop"])), "commands": int(f["lat_t"].size),
                    "unmatched_commands": p.unmatched, "failsafe_inputs": p.failsafe_inputs},
        "deadline": p.samples.report(pending, loop_misses),
        "controller": {"solve_ms": pct(finite(f["solve"])), "iters": pct(finite(f["iters"])),
                       "status_nonzero": int(p.status_nonzero), "telemetry": dict(p.telemetry),
                       "rx_frames": p.rx.get("rx_frames"), "rx_errors": p.rx.get("rx_errors")},
        "realtime": _realtime(p, f, rtf_windows, series),
        "failsafe": fs,
        "events": event_counts(p.events),
        "fault_windows": windows,
    }
    series["fault_windows"] = windows
    series["failsafe_windows"] = [(a["t"], a["t"] + a["duration_s"]) for a in fs["list"]]
    return Audit(report, series)


def _link_report(p: _Pass, series: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for topic in sorted(set(p.detectors) | set(p.undelivered) | set(p.refused)):
        parsed = ls.parse_link_topic(topic) or ("?", "?")
        det = p.detectors.get(topic)
        rep: dict[str, Any] = {"link": parsed[0], "direction": parsed[1]}
        rep.update(_direction_report(p, topic, parsed[1]))
        rep["records_without_delivery"] = p.undelivered.get(topic, 0)
        rep["refused"] = dict(sorted(p.refused.get(topic, {}).items()))
        if topic in p.ages:  # one-way delay: delivery time minus the sample's own timestamp
            rep["sample_age_ms"] = pct(np.frombuffer(p.ages[topic], dtype=float))
        rep["msg_types"] = {k: tm.stats() for k, tm in sorted(p.link_types.get(topic, {}).items())}
        out[topic] = rep
        events = getattr(det, "events", None)  # the detector's LinkEvents, if it keeps them
        if events is not None:
            series["link"][topic] = {k: (np.frombuffer(events.t[k], dtype=float),
                                         np.frombuffer(events.n[k], dtype=np.int32))
                                     for k in events.t}
        marked = p.sample_times.get(topic)
        if marked is not None and len(marked.log) > 2:
            series["jitter"][f"{topic} samples"] = jitter_series(marked)
    return out


def _direction_report(p: _Pass, topic: str, direction: str) -> dict[str, Any]:
    """One direction's link quality from its detector. A detector that can judge the
    answering direction (to_plant) against the samples' one has `report_against` (CAN: the
    command counters echo the samples'); a direction with nothing delivered reports empty."""
    det = p.detectors.get(topic)
    if det is None:
        return p.spare.report() if p.spare is not None else {}
    against = getattr(det, "report_against", None)
    if against is not None and direction == "to_plant":
        return against(p.detectors.get(topic.replace("/to_plant", "/to_controller")))
    return det.report()


def _realtime(p: _Pass, f: dict[str, np.ndarray], windows: tuple[float, ...],
              series: dict[str, Any]) -> dict[str, Any]:
    tm = p.times.get(ls.TOPIC_STEP_TIMING) or p.times.get(ls.TOPIC_PLANT_STATE)
    rtf: dict[str, Any] = {"overall": None}
    if tm is not None and len(tm.log) > 1:
        t = np.frombuffer(tm.log, dtype=np.int64) / 1e9
        w = (np.frombuffer(tm.pub, dtype=np.int64) - tm.pub[0]) / 1e9
        if w[-1] > w[0]:
            rtf["overall"] = float((t[-1] - t[0]) / (w[-1] - w[0]))
        for win in windows:
            mid, val = rtf_series(t, w, win)
            series["rtf"][win] = (mid, val)
            key = f"{win:g}s"
            rtf[key] = ({"windows": int(val.size), "min": float(val.min()),
                         "max": float(val.max()), "mean": float(val.mean())}
                        if val.size else {"windows": 0, "min": None, "max": None, "mean": None})
    return {"steps": p.steps, "overruns": p.overruns,
            "overrun_ratio": p.overruns / p.steps if p.steps else None,
            "lateness_ms": pct(finite(f["late_ms"])), "step_wall_ms": pct(finite(f["step_ms"])),
            "rtf": rtf}
