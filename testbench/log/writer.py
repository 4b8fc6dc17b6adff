"""Run log writer: one MCAP file per run, JSON messages, crash-safe periodic chunk flushing.

Why it looks like this:

- Chunked MCAP (mcap.writer.Writer) so a normally closed file is fully indexed (chunk and
  message indexes, statistics, summary) for fast seeking readers such as Foxglove.
- The mcap Writer only writes a chunk when it is full (``chunk_size``), so a killed run would
  lose up to a whole chunk. Every ``flush_period_s`` of wall time we call ``Writer.flush()``
  (public in mcap 1.6: closes the open chunk, writes it and its message indexes, flushes the
  stream). After a SIGKILL everything older than the period is in complete chunks in the OS
  page cache (that survives a process kill; ``fsync=True`` also covers a power loss, at a
  cost per flush). The check is one ``time.monotonic()`` comparison per write; a daemon thread
  also flushes when no write comes (a run stuck waiting for a controller still gets its last
  messages on disk).
- A realtime loop flushes at moments it chooses (``caller_flushes``: between steps, when the
  time to the next one allows): a flush compresses the chunk, about 0.85 ms for a 0.25 s
  chunk of a 1 kHz run, which inside a step made the next one late. ``write`` and the thread
  then flush only as a backstop, ``BACKSTOP`` periods late but never later than
  ``BACKSTOP_MAX_S`` nor past ``BACKSTOP_BYTES`` of unflushed messages: when steps overrun
  constantly the loop finds no time to flush, and a backstop flush inside a step must not
  compress an unbounded chunk (its cost grows with the bytes, about 8.5 us per kB).
- zstd chunk compression: the mcap package depends on ``zstandard``, compressing a 0.25 s chunk
  is cheap and shrinks JSON about six-fold. Falls back to no compression if it is missing.
- Thread-safe: one lock around the mcap Writer (link threads may log frames directly).
- The per-message path is ``testbench.log.fast_chunk`` (the same bytes as the library's
  ``add_message``, without its objects) and orjson; ``fast=False`` keeps the library's path
  (the tests compare the two files byte for byte).
"""

from __future__ import annotations

import base64
import json
import math
import os
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from testbench.log.fast_chunk import FastChunk
from testbench.log.fast_chunk import install as _install_fast_chunk

_orjson: Any
try:  # a dependency (the fast encoder); stdlib json if it is missing
    import orjson as _orjson
except ImportError:  # pragma: no cover - depends on the environment
    _orjson = None

__all__ = ["RunLogWriter", "available_compressions"]

LIBRARY = f"hilbench; {LIBRARY_IDENTIFIER}"
# a message record's adder: (channel id, sequence, log ns, publish ns, JSON bytes)
AddRecord = Callable[[int, int, int, int, bytes], None]
BACKSTOP = 4  # caller_flushes: write() and the thread flush this many periods late,
BACKSTOP_MAX_S = 0.5  # but at most this long after the last flush
BACKSTOP_BYTES = 128 * 1024  # or once this many message bytes are unflushed (~1 ms of zstd)


def available_compressions() -> list[str]:
    """Chunk compressions usable here without extra packages ("none" always)."""
    out = []
    try:
        import zstandard  # noqa: F401

        out.append("zstd")
    except ImportError:  # pragma: no cover
        pass
    try:
        import lz4.frame  # noqa: F401

        out.append("lz4")
    except ImportError:  # pragma: no cover
        pass
    out.append("none")
    return out


def _compression(name: str) -> CompressionType:
    name = name.lower()
    if name in ("none", ""):
        return CompressionType.NONE
    if name not in ("zstd", "lz4"):
        raise ValueError(f"compression must be zstd, lz4 or none, got {name!r}")
    if name not in available_compressions():
        return CompressionType.NONE
    return CompressionType.ZSTD if name == "zstd" else CompressionType.LZ4


def _default(obj: Any) -> Any:
    """JSON fallback for numpy scalars/arrays and bytes (only called for unknown types)."""
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return base64.b64encode(bytes(obj)).decode("ascii")
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return obj.tolist()
    if hasattr(obj, "item"):
        return obj.item()
    raise TypeError(f"cannot log {type(obj).__name__} as JSON")


def _finite(obj: Any) -> Any:
    """Replace NaN/inf with None: strict JSON readers (Foxglove) reject NaN literals."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (bytes, bytearray)):
        return _finite(obj.tolist())
    return obj


_std_encode = json.JSONEncoder(
    separators=(",", ":"),
    ensure_ascii=False,
    check_circular=False,
    allow_nan=False,
    default=_default,
).encode


def _encode_std(msg: Any) -> bytes:
    try:
        return _std_encode(msg).encode()
    except ValueError:  # non-finite float somewhere
        return _std_encode(_finite(msg)).encode()


# Not OPT_SERIALIZE_NUMPY: orjson would write a float32 by its own shortest digits, where the
# stdlib path writes the float64 it widens to; numpy values go through _default (tolist), so
# both encoders log the same values.
_ORJSON_OPTIONS = _orjson.OPT_NON_STR_KEYS if _orjson else 0


def _encode_orjson(msg: Any) -> bytes:
    # orjson writes NaN and Inf as null itself, as _finite does for the stdlib encoder
    try:
        return _orjson.dumps(msg, default=_default, option=_ORJSON_OPTIONS)
    except TypeError:  # what orjson refuses (an int beyond 64 bits): the stdlib's way
        return _encode_std(msg)


encode_json = _encode_orjson if _orjson is not None else _encode_std


def _with_wall(msg: Mapping[str, Any], wall_s: float) -> bytes:
    """``encode_json({**msg, "wall_s": wall_s})`` without copying the message: the field is
    appended to the encoded object (same keys, same order)."""
    data = encode_json(msg if isinstance(msg, dict) else dict(msg))
    tail = b'"wall_s":' + encode_json(wall_s) + b"}"
    return data[:-1] + (b"," + tail if len(data) > 2 else tail)


class RunLogWriter:
    """Writes one run's MCAP log; see the module doc for the crash-safety contract.

    ``wall_t0`` is the ``time.monotonic()`` of the run start (default: now) and
    ``start_unix_ns`` the matching Unix time (default: now); ``wall_s`` and ``publish_time``
    are measured from them.
    """

    def __init__(
        self,
        path: Path | str,
        flush_period_s: float = 0.25,
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        *,
        fsync: bool = False,
        background_flush: bool = True,
        wall_t0: float | None = None,
        start_unix_ns: int | None = None,
        profile: str = "",
        fast: bool = True,
    ) -> None:
        if flush_period_s <= 0:
            raise ValueError("flush_period_s must be > 0")
        self.path = Path(path)
        self.flush_period_s = float(flush_period_s)
        self._own_period = self.flush_period_s
        self._backstop_s = self.flush_period_s  # write() and the thread flush this late
        self._backstop_bytes = 0  # caller_flushes: unflushed bytes that flush (0: no cap)
        self._unflushed = 0  # message bytes written since the last flush
        self._fsync = fsync
        self._wall_t0 = time.monotonic() if wall_t0 is None else wall_t0
        self._start_ns = time.time_ns() if start_unix_ns is None else int(start_unix_ns)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=_compression(compression)
        )
        self._lock = threading.Lock()
        self._closed = False
        self._schemas: dict[tuple[str, str], int] = {}
        self._topics: dict[str, tuple[int, str, str]] = {}  # topic -> (id, schema name, data)
        self._seq: list[int] = [0]  # per channel id (ids start at 1)
        self._dirty = False
        self._dirty_since = 0.0
        self._chunk_size = chunk_size
        fast_path = _install_fast_chunk(self._writer) if fast else None
        self._fast: FastChunk | None = fast_path[0] if fast_path else None
        self._finalize_chunk: Callable[[], None] | None = fast_path[1] if fast_path else None
        self._writer.start(profile=profile, library=LIBRARY)
        self._flush_locked()  # header on disk before anything else
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if background_flush:
            self._thread = threading.Thread(target=self._flush_loop, name="mcap-flush", daemon=True)
            self._thread.start()

    # -- registration ---------------------------------------------------------------------
    def channel(
        self,
        topic: str,
        schema_name: str,
        schema: dict[str, Any],
        metadata: dict[str, str] | None = None,
    ) -> int:
        """Register a topic once (JSON Schema + JSON); the same topic again gives the same id."""
        data = json.dumps(schema, separators=(",", ":"), sort_keys=True)
        with self._lock:
            self._check_open()
            known = self._topics.get(topic)
            if known is not None:
                if known[1] != schema_name or known[2] != data:
                    raise ValueError(f"topic {topic!r} already registered with another schema")
                return known[0]
            sid = self._schemas.get((schema_name, data))
            if sid is None:
                sid = self._writer.register_schema(schema_name, "jsonschema", data.encode())
                self._schemas[(schema_name, data)] = sid
            cid = self._writer.register_channel(topic, "json", sid, dict(metadata or {}))
            self._topics[topic] = (cid, schema_name, data)
            self._seq.append(0)
            assert len(self._seq) == cid + 1
            return cid

    # -- data -----------------------------------------------------------------------------
    def wall_now(self) -> float:
        """Now as a message's ``wall_s`` (s since ``wall_t0``): what ``write`` stamps when
        given none, for a caller that writes the message later (``Recorder.hold``)."""
        return time.monotonic() - self._wall_t0

    def write(
        self,
        channel_id: int,
        log_time_s: float,
        msg: Mapping[str, Any],
        wall_s: float | None = None,
    ) -> None:
        """Log one message at simulation time ``log_time_s``.

        ``wall_s`` (s since run start) defaults to now; it is added to the message as field
        ``wall_s`` unless the message has one, and gives the MCAP publish_time.
        """
        now = time.monotonic()
        if wall_s is None:
            wall_s = now - self._wall_t0
        if "wall_s" in msg:
            data = encode_json(msg)
        elif _orjson is not None:
            data = _with_wall(msg, wall_s)
        else:
            data = encode_json({**msg, "wall_s": wall_s})
        self._add(channel_id, log_time_s, wall_s, data, now)

    def write_fresh(
        self,
        channel_id: int,
        log_time_s: float,
        msg: dict[str, Any],
        wall_s: float | None = None,
    ) -> None:
        """``write`` of a dict made for this one call, without a ``wall_s`` key: the field
        is added to the dict itself, so the message is encoded once, not once plus the
        field spliced on (the recorder's records, about a microsecond each). The same bytes
        as ``write``; the caller must not use the dict afterwards."""
        now = time.monotonic()
        if wall_s is None:
            wall_s = now - self._wall_t0
        msg["wall_s"] = wall_s
        if _orjson is None:
            data = _encode_std(msg)
        else:
            try:
                data = _orjson.dumps(msg, default=_default, option=_ORJSON_OPTIONS)
            except TypeError:  # what orjson refuses: as `write` encodes it
                del msg["wall_s"]
                data = _with_wall(msg, wall_s)
        self._add(channel_id, log_time_s, wall_s, data, now)

    def _add(self, channel_id: int, log_time_s: float, wall_s: float, data: bytes,
             now: float) -> None:
        """Put one encoded message into the open chunk (flushing when due)."""
        log_ns = round(log_time_s * 1e9)
        if log_ns < 0:
            raise ValueError(f"log time must be >= 0, got {log_time_s}")
        pub_ns = self._start_ns + round(wall_s * 1e9)
        with self._lock:
            if self._closed:
                raise ValueError("write to a closed RunLogWriter")
            seq = self._seq[channel_id]
            self._seq[channel_id] = (seq + 1) & 0xFFFFFFFF
            fast = self._fast
            if fast is not None:
                fast.add_record(channel_id, seq, log_ns, pub_ns, data)
                if len(fast.buf) > self._chunk_size and self._finalize_chunk is not None:
                    self._finalize_chunk()  # when the library's add_message would
            else:
                self._writer.add_message(channel_id, log_ns, data, pub_ns, seq)
            self._unflushed += len(data)
            if not self._dirty:
                self._dirty = True
                self._dirty_since = now
            if now - self._last_flush >= self._backstop_s or (
                    self._backstop_bytes and self._unflushed >= self._backstop_bytes):
                self._flush_locked()

    def hook_records(self, wrap: Callable[[AddRecord], AddRecord]) -> bool:
        """Let `wrap` see each message record as it goes into the chunk (channel id,
        sequence, log and publish time in ns, the JSON bytes the file holds): it is given
        the record adder and returns the one to use. Why: the run's metrics are handed
        over from these bytes instead of read back (testbench.results.handover). False,
        with nothing hooked, on the library's write path (`fast=False`)."""
        if self._fast is None:
            return False
        self._fast.add_record = wrap(self._fast.add_record)  # type: ignore[method-assign,assignment]
        return True

    def attach(self, name: str, data: bytes, media_type: str, log_time_s: float = 0.0) -> None:
        """Store a file (scenario, modelDescription.xml, DBC); on disk when this returns."""
        with self._lock:
            self._check_open()
            self._writer.add_attachment(
                create_time=time.time_ns(),
                log_time=max(0, round(log_time_s * 1e9)),
                name=name,
                media_type=media_type,
                data=bytes(data),
            )
            self._flush_locked()

    def metadata(self, name: str, data: Mapping[str, Any]) -> None:
        """Store a metadata record (values converted with str); on disk when this returns."""
        with self._lock:
            self._check_open()
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
            self._flush_locked()

    def flush(self) -> None:
        """Close the open chunk and push everything to the OS now."""
        with self._lock:
            self._check_open()
            self._flush_locked()

    def caller_flushes(self, period_s: float | None) -> None:
        """The caller flushes every `period_s` itself (`flush_due`, `flush`), at moments it
        chooses; `write` and the thread only as a backstop (BACKSTOP periods late, capped at
        BACKSTOP_MAX_S and BACKSTOP_BYTES). None: back to the writer's own period and
        flushing."""
        with self._lock:
            if period_s is None:
                self.flush_period_s = self._own_period
                self._backstop_s, self._backstop_bytes = self._own_period, 0
            else:
                if period_s <= 0:
                    raise ValueError("flush period must be > 0")
                self.flush_period_s = float(period_s)
                self._backstop_s = max(self.flush_period_s,
                                       min(BACKSTOP * self.flush_period_s, BACKSTOP_MAX_S))
                self._backstop_bytes = BACKSTOP_BYTES

    def flush_overdue(self) -> bool:
        """Halfway to the backstop (in time or bytes; no lock: a hint): a realtime loop that
        found no slack between its steps flushes now, between two steps, before a write
        inside the next step would."""
        if not self._dirty or not self._backstop_bytes:
            return False
        half_s = (self.flush_period_s + self._backstop_s) / 2
        return (time.monotonic() - self._last_flush >= half_s
                or 2 * self._unflushed >= self._backstop_bytes)

    def flush_due(self) -> bool:
        """Unflushed messages older than the flush period (no lock: a hint)."""
        return self._dirty and time.monotonic() - self._last_flush >= self.flush_period_s

    def maybe_flush(self) -> None:
        """Flush if the period has passed (cheap; for loops that idle without writing)."""
        if time.monotonic() - self._last_flush >= self.flush_period_s:
            with self._lock:
                if not self._closed:
                    self._flush_locked()

    def close(self) -> None:
        """Write the summary and footer (indexed file) and close; safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stop.set()
            try:
                self._writer.finish()
                self._file.flush()
                if self._fsync:
                    os.fsync(self._file.fileno())
            finally:
                self._file.close()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> RunLogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- internals --------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise ValueError("RunLogWriter is closed")

    def _flush_locked(self) -> None:
        self._writer.flush()  # finalises the open chunk (if it has messages), flushes stream
        if self._fsync:
            os.fsync(self._file.fileno())
        self._dirty = False
        self._unflushed = 0
        self._last_flush = time.monotonic()

    def _flush_loop(self) -> None:
        """Flush at latest ``flush_period_s`` (times the backstop) after the oldest
        unflushed write."""
        while True:
            with self._lock:
                if self._closed:
                    return
                period = self._backstop_s
                wait = self._dirty_since + period - time.monotonic() if self._dirty else period
                if wait <= 0:
                    try:
                        self._flush_locked()
                    except OSError:  # a full disk: the next write or close() reports it
                        return
                    continue
            if self._stop.wait(wait):
                return
