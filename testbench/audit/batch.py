"""One chunk's messages fed to the audit's pass (``core._Pass``): the fast way.

Why apart from the pass: ``_Pass.feed`` is the audit message by message, the reference the
fast way is checked against (``audit_log(reference=True)``, the tests compare the reports);
here the same state is filled with less Python per message:

- the two per-step topics (most of a log) as columns: their times appended as arrays, the
  step timing's three fields from ``steps.step_fields``. Their state is their own, so taking
  them out of the file order changes no number;
- ``/controller/telemetry`` (a topic of its own state too) a chunk's records at a time;
- the rest in file order (samples come before the commands that answer them), each topic
  through a handler made at its first message, a link direction's (``_LinkFeed``) with its
  state looked up once, not per record. What a handler does to the pass is what
  ``_Pass.feed`` does, step for step; the times it appends wait in lists until the end of
  the chunk (``_LinkFeed.flush``: an ``array.append`` is four list appends' worth).
"""

from __future__ import annotations

import json
from array import array
from binascii import a2b_base64
from typing import TYPE_CHECKING, Any

import numpy as np
import orjson

from testbench.audit.stats import Times
from testbench.audit.steps import step_fields
from testbench.log import schemas as ls
from testbench.log.reader import RawBatch

if TYPE_CHECKING:
    from hil.transports.base import Detector

# the audit's pass (``core._Pass``): by name only, as core imports this module (no cycle,
# not even for type checking: docs/architecture.md)
_Pass = Any

COLUMNS = (ls.TOPIC_PLANT_STATE, ls.TOPIC_STEP_TIMING)  # most of a log: taken as columns
COLUMN_SET = frozenset(COLUMNS)
_OWN_STATE = COLUMN_SET | {ls.TOPIC_CONTROLLER_TELEMETRY}  # taken apart from the file order
_loads = orjson.loads


def feed_batch(p: _Pass, batch: RawBatch) -> None:
    """One chunk's messages into the pass: what ``_Pass.feed`` of each, in file order, does."""
    for topic in COLUMNS:
        log, pub, start, end = batch.column(topic)
        if not log.size:
            continue
        tm = p.times.get(topic)
        if tm is None:
            tm = p.times[topic] = Times()
        tm.extend(log, pub)
        if topic == ls.TOPIC_STEP_TIMING:
            n, overruns, late, wall = step_fields(batch.table.data, start, end)
            p.steps += n
            p.overruns += overruns
            p.f["late_ms"].fromlist(late)  # floats (step_fields): half extend's cost
            p.f["step_ms"].fromlist(wall)
    _telemetry(p, batch)
    topics, _, logs, pubs, _, datas = batch.lists(skip=_OWN_STATE)
    links = p.link_feeds
    feed = p.feed
    for topic, log_ns, pub_ns, data in zip(topics, logs, pubs, datas, strict=True):
        handler = links.get(topic)
        if handler is not None:
            handler.feed(log_ns, pub_ns, data)
        elif topic.startswith(ls.LINK_TOPIC_PREFIX):
            tm = p.times.get(topic)
            if tm is None:
                tm = p.times[topic] = Times()
            links[topic] = handler = _LinkFeed(p, topic, tm)
            handler.feed(log_ns, pub_ns, data)
        else:
            feed(topic, log_ns, pub_ns, data)
    for handler in links.values():
        handler.flush()


def _telemetry(p: _Pass, batch: RawBatch) -> None:
    """The batch's ``/controller/telemetry``, a topic of its own state (``_Pass._telemetry``
    is all it touches): its times as arrays, then each record decoded, in its order."""
    log, pub, start, end = batch.column(ls.TOPIC_CONTROLLER_TELEMETRY)
    if not log.size:
        return
    tm = p.times.get(ls.TOPIC_CONTROLLER_TELEMETRY)
    if tm is None:
        tm = p.times[ls.TOPIC_CONTROLLER_TELEMETRY] = Times()
    tm.extend(log, pub)
    data, record = batch.table.data, p._telemetry
    for a, b in zip(start.tolist(), end.tolist(), strict=True):
        d = _decode(p, data[a:b])
        if d is not None:
            record(d)


class _LinkFeed:
    """One link direction's records: ``_Pass._link`` with the direction's state at hand.

    The arrival times go to lists first, each beside the ``Times`` it belongs to (made
    when ``_Pass._link`` makes it), moved there by ``flush`` at the end of each chunk: the
    same values in the same order, a list append a record instead of an ``array.append``
    (which parses its argument with a format string)."""

    __slots__ = ("p", "topic", "to_controller", "log", "pub", "by_type", "marked", "det",
                 "ages", "_held")

    def __init__(self, p: _Pass, topic: str, tm: Times) -> None:
        self.p, self.topic = p, topic
        self.to_controller = topic.endswith("/to_controller")
        self._held: list[tuple[Times, list[int], list[int]]] = []  # what flush moves
        self.log, self.pub = self._hold(tm)
        # msg_type -> its Times' list appends; made at the first delivered record
        self.by_type: dict[str, tuple[Any, Any]] | None = None
        self.marked: tuple[Any, Any] | None = None  # the samples' Times' list appends
        self.det: Detector | None = None
        self.ages: array | None = None

    def _hold(self, tm: Times) -> tuple[Any, Any]:
        """The list appends standing in for ``tm.log.append`` and ``tm.pub.append``."""
        log: list[int] = []
        pub: list[int] = []
        self._held.append((tm, log, pub))
        return log.append, pub.append

    def flush(self) -> None:
        """The held times into their ``Times`` (the end of a chunk: before anything reads
        them), as ``array.append`` of each would have put them."""
        for tm, log, pub in self._held:
            if log:
                tm.log.frombytes(np.array(log, dtype=np.int64).tobytes())
                tm.pub.frombytes(np.array(pub, dtype=np.int64).tobytes())
                log.clear()
                pub.clear()

    def feed(self, log_ns: int, pub_ns: int, data: bytes) -> None:
        """``_Pass._link`` of one record, in two calls (not four: the link records are
        most of the audit's Python)."""
        p = self.p
        d = _decode(p, data)
        if d is None:
            return
        if p.new_detector is None:
            p._choose_detectors()
        get = d.get
        if p.legacy_mark is None:  # as _Pass._sample_t, inline (once per record)
            v = get("sample_t")
            sample_t = float(v) if isinstance(v, int | float) else None
        else:
            sample_t = p.legacy_mark(d)
        if sample_t is not None and self.to_controller and get("copy", 0) == 0:
            p.samples.sample(int(round(sample_t * 1e6)), get("send_t", log_ns / 1e9),
                             get("send_wall_s", 0.0))
        fate = get("fate")
        if fate == "rejected":
            p._refused(self.topic, d)
            return
        deliver_t = get("deliver_t")
        if deliver_t is None and fate == "sent":  # legacy: no impairment layer
            deliver_t = get("send_t")
        if not isinstance(deliver_t, int | float):  # missing (dropped) or not a time
            p.undelivered[self.topic] = p.undelivered.get(self.topic, 0) + 1
            return
        self._deliver(log_ns, pub_ns, d, deliver_t, sample_t is not None)

    def _deliver(self, log_ns: int, pub_ns: int, d: dict[str, Any], deliver_t: float,
                 is_sample: bool) -> None:
        """A delivered frame: its arrival times (the direction's, its type's, its
        samples'), then its bytes to the direction's detector."""
        p = self.p
        get = d.get
        self.log(log_ns)
        self.pub(pub_ns)
        by_type = self.by_type
        if by_type is None:
            by_type = self.by_type = {}
            p.link_types.setdefault(self.topic, {})
        kind = get("msg_type", "?")
        if type(kind) is not str:
            kind = "?"
        mt = by_type.get(kind)
        if mt is None:
            mt = by_type[kind] = self._hold(p.link_types[self.topic].setdefault(kind, Times()))
        mt[0](log_ns)
        mt[1](pub_ns)
        if is_sample:
            st = self.marked
            if st is None:
                st = self.marked = self._hold(p.sample_times.setdefault(self.topic, Times()))
            st[0](log_ns)
            st[1](pub_ns)
        det = self.det
        if det is None:
            assert p.new_detector is not None  # chosen above
            det = self.det = p.detectors[self.topic] = p.new_detector()
        try:
            raw = a2b_base64(get("raw") or "")
        except (ValueError, TypeError):
            raw = b""
        sampled = det.feed(deliver_t, raw, d)
        if sampled is not None:  # the sample's own timestamp says when it was taken
            if self.ages is None:
                self.ages = p.ages.setdefault(self.topic, array("d"))
            self.ages.append((deliver_t - sampled) * 1e3)


def _decode(p: _Pass, data: bytes) -> Any:
    """A payload as ``_Pass._object`` reads it: orjson, else the standard library (NaN,
    huge ints); None (counted as undecodable) when that fails too or is not an object."""
    try:
        d = _loads(data)
    except orjson.JSONDecodeError:
        try:
            d = json.loads(data)
        except ValueError:
            d = None
    if type(d) is not dict:  # broken, or JSON that is not an object (``_Pass._object``)
        p.bad_json += 1
        return None
    return d
