"""The scenario's `[reference]` section: what the tracking metrics compare each signal with.

Why a section of its own: the built-in references (a named trajectory, or the `ref_<axis>`
telemetry a controller reports) know only x, y, z and psi, so a third-party plant with other
signals had nothing to be judged on. `[reference.signals]` maps any bound state signal to a
reference of its own, and the built-in references are the same mapping made implicitly
(`testbench.results.tracking`):

    [reference.signals]
    depth = { file = "depth_ref.csv", column = "depth" }   # CSV or Parquet, time column "t",
                                                          # linear interpolation, ends held
    heading = { telemetry = "ref_heading" }               # a value the controller reports
    x_follower = { signal = "x_leader" }                  # another bound signal
    altitude = { value = 1.5, band = 0.02 }               # a constant set-point

`band` (default `settling_band`, 0.05 in the signal's unit) is the settling band of the
overshoot metric. Everything is checked at load time: a signal the binding does not have, a
file that does not exist or has no such column is one problem naming the file and the closest
names.
"""

from __future__ import annotations

import csv
import difflib
import math
import re
from collections.abc import Collection
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from testbench.results.criteria import SIGNAL_CRITERIA
from testbench.scenario.problems import Problems, is_number

if TYPE_CHECKING:  # imported in `at`: the loader runs before `hilbench run` forks its worker
    import numpy as np

REFERENCE_SOURCES = ("telemetry",)  # `[reference] source`: where the reference comes from
KINDS = ("file", "telemetry", "signal", "value")  # what one [reference.signals] entry names
SETTLING_BAND = 0.05  # the default settling band, in the signal's unit
MAX_ROWS = 10_000_000  # a reference file's rows
MAX_BYTES = 256 << 20  # and its size: read whole, at load time
_WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}")


@dataclass(frozen=True)
class SignalReference:
    """The reference of one tracked signal: `kind` is one of KINDS; `name` the telemetry
    value or the other signal; `t`/`v` a file's time series; `value` a constant."""

    kind: str
    name: str = ""
    t: tuple[float, ...] = ()
    v: tuple[float, ...] = ()
    value: float = 0.0
    band: float = SETTLING_BAND
    origin: str = ""  # where it came from, for a reader: "ref.csv column depth"

    def at(self, t: np.ndarray) -> np.ndarray:
        """The reference at times `t` (file and value kinds; np.interp holds the ends)."""
        import numpy as np

        if self.kind == "value":
            return np.full(t.shape, self.value)
        return np.interp(t, np.asarray(self.t), np.asarray(self.v))


@dataclass(frozen=True)
class Tracking:
    """`[reference.signals]` and the settling band: the explicitly tracked signals."""

    signals: dict[str, SignalReference] = field(default_factory=dict)
    band: float = SETTLING_BAND


def parse_reference(c: Problems, doc: dict, base: Path) -> tuple[dict, Tracking]:
    """`[reference]`: a named reference (`name` and its parameters: numbers, strings,
    booleans) or `source = "telemetry"`, plus `signals` and `settling_band`. Returns the
    named part (what the controller's `{reference}` word is made of) and the tracking map;
    signal names are checked later, against the binding (`check_signals`)."""
    t = doc.get("reference", {})
    if not isinstance(t, dict) or not isinstance(t.get("name", ""), str):
        c.bad("reference", t, 'a table with name = "case1" and optional parameters')
        return {}, Tracking()
    band = c.number(t, "reference.settling_band", SETTLING_BAND, hi=1e9, positive=True)
    signals = _signals(c, t.get("signals", {}), base, band)
    ok = True
    if "source" in t and c.one_of("reference.source", t["source"], REFERENCE_SOURCES) is None:
        ok = False
    named = {k: v for k, v in t.items() if k not in ("signals", "settling_band")}
    for k, v in named.items():
        if k == "source":
            continue
        good = (is_number(v) or isinstance(v, bool)
                or (isinstance(v, str) and "\0" not in v and len(v) <= 256))
        if not good or not _WORD.fullmatch(k):
            c.bad(f"reference.{k}"[:200], v if not isinstance(v, str) else v[:200],
                  "a parameter name (letters, digits, _) = a finite number, boolean or short "
                  "string")
            ok = False
    return (named if ok else {}), Tracking(signals, band)


def _signals(c: Problems, table: object, base: Path,
             band: float) -> dict[str, SignalReference]:
    if not isinstance(table, dict):
        c.bad("reference.signals", table, "a table of signal = { file | telemetry | signal "
              "| value = ... }")
        return {}
    out = {}
    for name, entry in table.items():
        key = f"reference.signals.{name}"[:200]
        if is_number(entry):
            entry = {"value": entry}
        if not isinstance(entry, dict) or len(set(entry) & set(KINDS)) != 1:
            c.bad(key, entry, f"a table with exactly one of {list(KINDS)} (and optional "
                  "column, time, band), or a number")
            continue
        c.unknown(entry, {*KINDS, "column", "time", "band"}, key)
        ref = _entry(c, key, entry, base, c.number(entry, f"{key}.band", band, hi=1e9,
                                                   positive=True))
        if ref is not None:
            out[str(name)] = ref
    return out


def _entry(c: Problems, key: str, entry: dict, base: Path,
           band: float) -> SignalReference | None:
    kind = next(k for k in KINDS if k in entry)
    raw = entry[kind]
    if kind == "value":
        if not is_number(raw):
            c.bad(f"{key}.value", raw, "a finite number")
            return None
        return SignalReference("value", value=float(raw), band=band, origin=f"value {raw}")
    if not isinstance(raw, str) or not raw or "\0" in raw or len(raw) > 256:
        c.bad(f"{key}.{kind}", raw, "a non-empty string of at most 256 characters")
        return None
    if kind != "file":
        return SignalReference(kind, name=raw, band=band, origin=f"{kind} {raw}")
    column, time = entry.get("column", key.rsplit(".", 1)[-1]), entry.get("time", "t")
    if not (isinstance(column, str) and isinstance(time, str)):
        c.bad(f"{key}.column", [column, time], "column and time: column names (strings)")
        return None
    path = Path(raw) if Path(raw).is_absolute() else (base / raw)
    series = read_series(c, key, path, time, column)
    if series is None:
        return None
    return SignalReference("file", t=series[0], v=series[1], band=band,
                           origin=f"{raw} column {column}")


def read_series(c: Problems, key: str, path: Path, time: str,
                column: str) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """A time column and a value column of a CSV or Parquet file (one problem, naming the
    file and the closest columns, if it cannot be used)."""
    try:
        size = path.stat().st_size if path.is_file() else -1
    except (OSError, ValueError):  # a path the OS refuses (too long)
        size = -1
    if size < 0:
        c.bad(f"{key}.file", str(path)[:200], "an existing CSV or Parquet file (a relative "
              "path is relative to the scenario's folder)")
        return None
    if size > MAX_BYTES:
        c.bad(f"{key}.file", str(path)[:200], f"a reference file of at most {MAX_BYTES >> 20} "
              f"MiB (it has {size >> 20} MiB)")
        return None
    try:
        if path.suffix.lower() in (".parquet", ".pq"):
            columns = _parquet(path)
        else:
            columns = _csv(path)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        c.bad(f"{key}.file", str(path), f"a readable CSV or Parquet file with columns "
              f"'{time}' and '{column}' ({type(exc).__name__}: {str(exc)[:200]})")
        return None
    for name in (time, column):
        if name not in columns:
            close = difflib.get_close_matches(name, list(columns), n=3)
            hint = f" (closest: {', '.join(close)})" if close else ""
            c.bad(f"{key}.{'time' if name == time else 'column'}", name,
                  f"a column of {path}: {sorted(columns)[:20]}{hint}")
            return None
    try:
        t = tuple(float(x) for x in columns[time])
        v = tuple(float(x) for x in columns[column])
    except (TypeError, ValueError) as exc:
        c.bad(f"{key}.file", str(path), f"numbers in columns '{time}' and '{column}' ({exc})")
        return None
    good = (t and all(map(math.isfinite, t)) and all(map(math.isfinite, v))
            and all(b > a for a, b in zip(t, t[1:], strict=False)))
    if not good:
        c.bad(f"{key}.file", str(path), f"at least one row, finite numbers, and '{time}' "
              "strictly increasing")
        return None
    return t, v


def _csv(path: Path) -> dict[str, list[str]]:
    with path.open(newline="") as f:
        rows = csv.reader(f)
        head = [h.strip() for h in next(rows, [])]
        if not head:
            raise ValueError("no header row")
        cols: dict[str, list[str]] = {h: [] for h in head}
        for n, row in enumerate(rows):
            if n >= MAX_ROWS:
                raise ValueError(f"more than {MAX_ROWS} rows")
            if not row:
                continue
            if len(row) != len(head):
                raise ValueError(f"row {n + 2} has {len(row)} fields, the header {len(head)}")
            for h, x in zip(head, row, strict=True):
                cols[h].append(x)
    return cols


def _parquet(path: Path) -> dict[str, list]:
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow's own errors (ArrowInvalid, ...)
        raise ValueError(str(exc)) from None
    if table.num_rows > MAX_ROWS:
        raise ValueError(f"more than {MAX_ROWS} rows")
    return {name: table.column(name).to_pylist() for name in table.column_names}


def check_signals(c: Problems, tracking: Tracking, criteria: dict[str, float],
                  binding_path: Path, signals: Collection[str]) -> None:
    """Every tracked signal, every signal a reference names and every signal a per-signal
    criterion names is a state signal of the binding (else: the closest names)."""
    known = sorted(signals)
    for name, ref in tracking.signals.items():
        _known(c, f"reference.signals.{name}", name, binding_path, known)
        if ref.kind == "signal":
            _known(c, f"reference.signals.{name}.signal", ref.name, binding_path, known)
    for key in criteria:
        prefix, _, name = key.partition(".")
        if prefix in SIGNAL_CRITERIA:
            _known(c, f"criteria.{key}", name, binding_path, known)


def _known(c: Problems, key: str, name: str, binding_path: Path, known: list[str]) -> None:
    if name in known:
        return
    close = difflib.get_close_matches(name, known, n=3)
    hint = f" (closest: {', '.join(close)})" if close else ""
    c.bad(key[:200], name[:200], f"a state signal of the binding {binding_path}{hint}")


def parse_criteria(c: Problems, doc: dict, fixed: Collection[str]) -> dict[str, float]:
    """`[criteria]`: the fixed keys of the metrics table, and the per-signal ones written
    `max_rmse.depth = 0.1` (TOML makes that a table `max_rmse = { depth = 0.1 }`) or quoted
    `"max_rmse.depth" = 0.1`; every limit a number >= 0."""
    t = doc.get("criteria", {})
    if not isinstance(t, dict):
        c.bad("criteria", t, "a table")
        return {}
    flat: dict[str, object] = {}
    for k, v in t.items():
        if k in SIGNAL_CRITERIA and isinstance(v, dict):
            flat.update({f"{k}.{s}": lim for s, lim in v.items()})
        else:
            flat[k] = v
    out = {}
    for k, v in flat.items():
        prefix, dot, name = k.partition(".")
        if k in fixed or (dot and prefix in SIGNAL_CRITERIA and _WORD.fullmatch(name)):
            if is_number(v) and v >= 0:
                out[k] = float(v)
            else:
                c.bad(f"criteria.{k}"[:200], v, "a number in [0.0, inf]")
        else:
            allowed = [*sorted(fixed), *(f"{p}.<signal>" for p in SIGNAL_CRITERIA)]
            close = difflib.get_close_matches(k, allowed, n=3)
            hint = f" (closest: {', '.join(close)})" if close else ""
            c.bad(f"criteria.{k}"[:200], v, f"one of the keys {allowed}{hint}")
    return out
