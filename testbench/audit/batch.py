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
_NUMBER = (int, float)  # isinstance's test of ``int | float``, without a union a call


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
        try:  # _decode, inline (a call per record)
            d = _loads(data[a:b])
        except orjson.JSONDecodeError:
            d = _stdlib(data[a:b])
        if type(d) is dict:
            record(d)
        else:
            p.bad_json += 1


class _LinkFeed:
    """One link direction's records: ``_Pass._link`` with the direction's state at hand.

    The arrival times go to lists first, each beside the ``Times`` it belongs to (made
    when ``_Pass._link`` makes it), moved there by ``flush`` at the end of each chunk: the
    same values in the same order, a list append a record instead of an ``array.append``
    (which parses its argument with a format string)."""

    __slots__ = ("p", "topic", "to_controller", "log", "pub", "types", "by_type", "marked",
                 "det", "ages", "_held")

    def __init__(self, p: _Pass, topic: str, tm: Times) -> None:
        self.p, self.topic = p, topic
        self.to_controller = topic.endswith("/to_controller")
        self._held: list[tuple[Times, list[int], list[int]]] = []  # what flush moves
        self.log, self.pub = self._hold(tm)
        # made here, not at the first delivered record as ``_Pass._times`` does: an empty
        # entry reports as none (``core._link_report``), and the record needs no test
        self.types = p.link_types.setdefault(topic, {})  # msg_type -> Times
        self.by_type: dict[str, tuple[Any, Any]] = {}  # msg_type -> its list appends
        self.marked = self._hold(p.sample_times.setdefault(topic, Times()))  # the samples'
        # made at the direction's first delivered frame (``_new_kind``), before any use
        self.det: Detector = None  # type: ignore[assignment]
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
        """``_Pass._link`` of one record, in one call (the link records are most of the
        audit's Python, and a call costs as much as a dozen of the lines here)."""
        p = self.p
        try:  # _decode, inline (a call per record)
            d = _loads(data)
        except orjson.JSONDecodeError:
            d = _stdlib(data)
        if type(d) is not dict:
            p.bad_json += 1
            return
        if p.new_detector is None:
            p._choose_detectors()
        get = d.get
        if p.legacy_mark is None:  # as _Pass._sample_t, inline (once per record)
            v = get("sample_t")
            sample_t = float(v) if isinstance(v, _NUMBER) else None
        else:
            sample_t = p.legacy_mark(d)
        if sample_t is not None and self.to_controller and get("copy", 0) == 0:
            p.samples.sample(int(round(sample_t * 1e6)), get("send_t", log_ns / 1e9),
                             get("send_wall_s", 0.0))
        fate = get("fate")
        if fate == "rejected":
            p._refused(self.topic, d)
            return
        deliver_t = get("deliver_t")  # (None and "sent": legacy, no impairment layer)
        deliver_t = get("send_t") if deliver_t is None and fate == "sent" else deliver_t
        if not isinstance(deliver_t, _NUMBER):  # missing (dropped) or not a time
            p.undelivered[self.topic] = p.undelivered.get(self.topic, 0) + 1
            return
        # a delivered frame: its arrival times (the direction's, its type's, its samples'),
        # then its bytes to the direction's detector
        self.log(log_ns)
        self.pub(pub_ns)
        kind = get("msg_type", "?")
        kind = kind if type(kind) is str else "?"
        mt = self.by_type.get(kind)
        if mt is None:  # (the direction's first delivered frame makes its detector here)
            mt = self._new_kind(kind)
        mt[0](log_ns)
        mt[1](pub_ns)
        if sample_t is not None:
            st = self.marked
            st[0](log_ns)
            st[1](pub_ns)
        try:
            raw = a2b_base64(get("raw") or "")
        except (ValueError, TypeError):
            raw = b""
        sampled = self.det.feed(deliver_t, raw, d)
        if sampled is not None:  # the sample's own timestamp says when it was taken
            self._age(deliver_t - sampled)

    def _new_kind(self, kind: str) -> tuple[Any, Any]:
        """The first delivered frame of a ``msg_type``: its ``Times``' list appends (and at
        the direction's first, its detector, as ``_Pass._link`` makes it)."""
        p = self.p
        if self.det is None:
            assert p.new_detector is not None  # chosen at the first decoded record
            self.det = p.detectors[self.topic] = p.new_detector()
        mt = self.by_type[kind] = self._hold(self.types.setdefault(kind, Times()))
        return mt

    def _age(self, age_s: float) -> None:
        """A delivered sample's age at delivery (ms), as ``_Pass._link`` keeps it."""
        if self.ages is None:
            self.ages = self.p.ages.setdefault(self.topic, array("d"))
        self.ages.append(age_s * 1e3)


def _decode(p: _Pass, data: bytes) -> Any:
    """A payload as ``_Pass._object`` reads it: orjson, else the standard library (NaN,
    huge ints); None (counted as undecodable) when that fails too or is not an object."""
    try:
        d = _loads(data)
    except orjson.JSONDecodeError:
        d = _stdlib(data)
    if type(d) is not dict:  # broken, or JSON that is not an object (``_Pass._object``)
        p.bad_json += 1
        return None
    return d


def _stdlib(data: bytes) -> Any:
    """What orjson refuses, the standard library's way (NaN, huge ints), else None."""
    try:
        return json.loads(data)
    except ValueError:
        return None
