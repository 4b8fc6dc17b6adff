"""A run log's topics as tables (pyarrow), one per topic, signals as columns: what Parquet and
CSV exports write and what `topic_table`/`topic_frame` hand to pandas or polars.

Why Arrow: one columnar table goes to Parquet, CSV, pandas (`to_pandas`) and polars
(`from_arrow`) without a copy per library, and pandas stays optional.

How a message becomes a row (every topic the same way):
- `log_time_s` first: the message's MCAP log time, simulation seconds (every topic has it,
  so tables join on it);
- the `signals` object of /plant/state, /plant/inputs and /plant/applied: one column per
  signal, under the signal's own name (`x`, `tau_u`); a name that another field already uses
  keeps its prefix (`signals.t`);
- any other nested object: dotted columns (`fields.Thrust`, `details.pid`, `timestamp.sec`);
- a list: its JSON text (`details.argv`);
- `raw` on link topics (the frame's bytes, base64 in the log): bytes (binary in Parquet,
  hex text in CSV);
- /controller/telemetry (one named scalar per message) becomes wide: one row per
  (`t`, `sample_t`) with a column per telemetry name (`solve_ms`, ...); a name seen twice
  for the same sample starts a new row, so nothing is lost (`pivot=False` keeps the log's
  long form: `name`, `value`).
A field missing from some messages is null there; a column whose values mix types (a
producer's extra field) is text.
"""

from __future__ import annotations

import base64
import binascii
import json
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import pyarrow as pa

from testbench.log import schemas as ls
from testbench.log.reader import ReadSummary, read_log

SIGNAL_TOPICS = (ls.TOPIC_PLANT_STATE, ls.TOPIC_PLANT_INPUTS, ls.TOPIC_PLANT_APPLIED)
TIME_COLUMN = "log_time_s"


_SCALARS = (int, float, str, bool, type(None))


def flatten(data: dict[str, Any], signals: bool = False) -> dict[str, Any]:
    """One message as a flat row (rules in the module docstring)."""
    row: dict[str, Any] = {}
    lifted = data.get("signals") if signals else None
    for key, value in data.items():
        if type(value) in _SCALARS and key != "raw":  # the common case, without a call
            row[key] = value
        elif not (key == "signals" and isinstance(lifted, dict)):
            _put(row, key, value)
    if isinstance(lifted, dict):
        for name, value in lifted.items():
            _put(row, f"signals.{name}" if name in row or name == TIME_COLUMN else name, value)
    return row


def _put(row: dict[str, Any], key: str, value: Any) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _put(row, f"{key}.{k}", v)
    elif isinstance(value, list):
        row[key] = json.dumps(value)
    elif key == "raw" and isinstance(value, str):
        try:
            row[key] = base64.b64decode(value, validate=True)
        except (binascii.Error, ValueError):
            row[key] = value
    else:
        row[key] = value


class _Columns:
    """Rows gathered column-wise (less memory than rows of dicts); a column is padded with
    nulls where rows lack it, when it is next written and at the end."""

    def __init__(self) -> None:
        self.cols: dict[str, list[Any]] = {TIME_COLUMN: []}
        self.n = 0

    def add(self, log_time_s: float, row: dict[str, Any]) -> None:
        n, cols = self.n, self.cols
        cols[TIME_COLUMN].append(log_time_s)
        for key, value in row.items():
            if key == TIME_COLUMN:  # a producer's own field of that name: ours wins
                continue
            col = cols.get(key)
            if col is None:
                col = cols[key] = [None] * n
            elif len(col) < n:
                col.extend([None] * (n - len(col)))
            col.append(value)
        self.n = n + 1

    def table(self) -> pa.Table:
        for col in self.cols.values():
            col.extend([None] * (self.n - len(col)))
        return pa.table({k: _array(v) for k, v in self.cols.items()})


def _array(values: list[Any]) -> pa.Array:
    try:
        return pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
        return pa.array([None if v is None else _text(v) for v in values], pa.string())


def _text(v: Any) -> str:
    return v.hex() if isinstance(v, bytes) else str(v)


class _Telemetry:
    """Long telemetry messages into wide rows (see the module docstring)."""

    def __init__(self, out: _Columns) -> None:
        self.out = out
        self.key: tuple[Any, Any] | None = None
        self.row: dict[str, Any] = {}
        self.time = 0.0

    def add(self, log_time_s: float, data: dict[str, Any]) -> None:
        key, name = (data.get("t"), data.get("sample_t")), str(data.get("name", ""))
        if key != self.key or name in self.row:
            self.flush()
            self.key, self.time = key, log_time_s
            self.row = {"t": key[0], "sample_t": key[1]}
            if "wall_s" in data:
                self.row["wall_s"] = data["wall_s"]
        self.row[name] = data.get("value")

    def flush(self) -> None:
        if self.key is not None:
            self.out.add(self.time, self.row)
        self.key, self.row = None, {}


def read_tables(log: Path | str, topics: Iterable[str] | None = None, *, pivot: bool = True,
                summary: ReadSummary | None = None) -> dict[str, pa.Table]:
    """Every (wanted) topic of the log as a table, in one tolerant pass (a damaged log gives
    what is intact; `summary` says what was skipped). Topics without messages are absent."""
    cols: dict[str, _Columns] = {}
    tele: _Telemetry | None = None
    for m in read_log(log, topics, summary):
        c = cols.get(m.topic)
        if c is None:
            c = cols[m.topic] = _Columns()
        if m.topic == ls.TOPIC_CONTROLLER_TELEMETRY and pivot:
            tele = tele or _Telemetry(c)
            tele.add(m.log_time_s, m.data)
        else:
            c.add(m.log_time_s, flatten(m.data, signals=m.topic in SIGNAL_TOPICS))
    if tele is not None:
        tele.flush()
    return {t: c.table() for t, c in cols.items() if c.n}


def topic_table(log: Path | str, topic: str, *, pivot: bool = True) -> pa.Table:
    """One topic as a pyarrow Table (KeyError if the log has no message on it)."""
    tables = read_tables(log, [topic], pivot=pivot)
    if topic not in tables:
        raise KeyError(f"{log} has no messages on {topic}")
    return tables[topic]


def topic_frame(log: Path | str, topic: str, library: str = "pandas", *,
                pivot: bool = True) -> Any:
    """One topic as a pandas DataFrame (`library="pandas"`, needs pandas installed:
    `pip install hilbench[dataframe]`) or a polars one (`"polars"`)."""
    if library not in ("pandas", "polars"):
        raise ValueError(f"library: expected 'pandas' or 'polars', got {library!r}")
    try:
        __import__(library)
    except ImportError as exc:
        extra = " (pip install 'hilbench[dataframe]')" if library == "pandas" else ""
        raise ImportError(f"topic_frame(..., {library!r}) needs {library}{extra}; "
                          "topic_table gives the pyarrow Table without it") from exc
    table = topic_table(log, topic, pivot=pivot)
    if library == "pandas":
        return table.to_pandas()
    import polars

    return polars.from_arrow(table)


def for_csv(table: pa.Table) -> pa.Table:
    """Binary columns (frame bytes) as hex text: CSV has no bytes."""
    out = table
    for i, f in enumerate(table.schema):
        if pa.types.is_binary(f.type) or pa.types.is_large_binary(f.type):
            hexed = pa.array([None if b is None else b.hex()
                              for b in table.column(i).to_pylist()], pa.string())
            out = out.set_column(i, f.name, hexed)
    return out


def iter_topics(tables: dict[str, pa.Table]) -> Iterator[tuple[str, pa.Table]]:
    """Tables in a stable order: the standard topics first, then the rest by name."""
    order = {t: i for i, t in enumerate(ls.STANDARD_TOPICS)}
    yield from sorted(tables.items(), key=lambda kv: (order.get(kv[0], len(order)), kv[0]))
