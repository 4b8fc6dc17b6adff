"""`hilbench compare A B`: the metric deltas between two runs or two campaigns (cases matched
by id), and whether B regressed on A beyond the stated tolerances: the CI gate for a team that
changes a controller.

Which metrics, which direction: the one metric table (`testbench.results.criteria.METRICS`).
A metric whose criterion passes at most a limit (`max_...`) regresses when it grows, one that
passes at least a limit (`min_...`) when it shrinks; a metric without a criterion has no
direction, so a tolerance stated for it bounds its change either way.

What is gated: by default the metrics the case's scenario is judged by (its `[criteria]` and
the built-in ones, read from the scenario attached to each side's log), each at 5 % relative;
`--tolerance METRIC=REL` (a fraction of A's value), `METRIC=abs:X` (an absolute bound) or
`METRIC=off` sets one metric's tolerance, and gates a metric the scenario does not judge;
`*=...` sets the default. A wall-clock metric (solve time, real-time factor) is not gated
unless the scenario judges it or a tolerance names it, so a lockstep comparison does not fail
on the machine's speed. A case that passed in A and does not pass in B is a regression
whatever its metrics. Runs of different scenarios are compared all the same, with every
scenario key that differs listed first.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path

from testbench.results.criteria import METRICS, key_metrics
from testbench.store.collect import Run, StoreError, kind, load_campaign, load_run
from testbench.store.scenarios import differences, judged_by, scenario_doc

ALL = "*"
_EPS = 1e-12
_BY_CRITERION = {m.criterion: m for m in METRICS if m.criterion}
_DIRECTION = {m.column: m.compare for m in METRICS}


@dataclass(frozen=True)
class Tolerance:
    value: float
    absolute: bool = False

    def allows(self, a: float, delta: float) -> bool:
        limit = self.value if self.absolute else self.value * abs(a)
        return abs(delta) <= max(limit, 1e-9 * abs(a)) + _EPS

    def __str__(self) -> str:
        if math.isinf(self.value):
            return "off"
        return f"abs {self.value:g}" if self.absolute else f"{self.value * 100:g} %"


DEFAULT = Tolerance(0.05)


def parse_tolerances(items: list[str] | None) -> dict[str, Tolerance]:
    """`METRIC=REL`, `METRIC=abs:X`, `METRIC=off`; `*` for every gated metric."""
    out: dict[str, Tolerance] = {}
    columns = [m.column for m in METRICS]
    for item in items or ():
        name, sep, text = item.partition("=")
        if not sep:
            raise StoreError(f"compare --tolerance {item}: expected METRIC=REL, METRIC=abs:X "
                             "or METRIC=off")
        if name != ALL and name not in columns:
            hint = ([c for c in columns if c.startswith(name)]
                    or difflib.get_close_matches(name, columns, n=1))
            raise StoreError(f"compare --tolerance {item}: no metric {name!r}"
                             + (f"; did you mean {hint[0]}?" if hint else
                                f" (metrics: {', '.join(columns)})"))
        absolute = text.startswith("abs:")
        try:
            value = math.inf if text == "off" else float(text.removeprefix("abs:"))
        except ValueError:
            value = -1.0
        if not value >= 0:
            raise StoreError(f"compare --tolerance {item}: expected a number >= 0 (a fraction "
                             "of A's value), abs:X or off")
        out[name] = Tolerance(value, absolute)
    return out


@dataclass
class Side:
    path: Path
    kind: str  # "run" | "campaign"
    name: str
    runs: dict[str, Run]


def load_side(path: Path) -> Side:
    k = kind(path)
    if k == "campaign":
        camp = load_campaign(path)
        return Side(camp.dir, k, str(camp.summary["campaign"]), {r.id: r for r in camp.runs})
    if k == "run":
        run = load_run(path)
        return Side(run.dir, k, run.id, {run.id: run})
    if not path.exists():
        raise StoreError(f"compare: {path}: no such folder")
    raise StoreError(f"compare: {path}: neither a run folder (result.json) nor a campaign "
                     "folder (summary.json)")


@dataclass
class Row:
    case: str
    metric: str
    a: float | None
    b: float | None
    status: str  # same | better | worse | changed | regression | only in A | only in B
    tolerance: str = ""  # "" when the metric is not gated

    @property
    def delta(self) -> float | None:
        return None if self.a is None or self.b is None else self.b - self.a

    @property
    def relative(self) -> float | None:
        d = self.delta
        return None if d is None or not self.a else d / abs(self.a)


@dataclass
class Comparison:
    a: Side
    b: Side
    rows: list[Row] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    regressions: list[str] = field(default_factory=list)
    matched: int = 0


def _metrics(r: Run) -> dict[str, object]:
    return key_metrics(r.result) if r.result else dict((r.case or {}).get("metrics") or {})


def _verdict(r: Run) -> str:
    return str((r.case or {}).get("verdict") or (r.result or {}).get("verdict") or "error")


def _num(v: object) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def _status(direction: str, delta: float, a: float, tol: Tolerance | None) -> str:
    worse = delta > 0 if direction == "max" else delta < 0 if direction == "min" else delta != 0
    better = delta != 0 and not worse and direction in ("max", "min")
    if tol is not None and worse and not tol.allows(a, delta):
        return "regression"
    if abs(delta) <= 1e-9 * abs(a) + _EPS:
        return "same"
    return "better" if better else "worse" if direction else "changed"


def _case(c: Comparison, label: str, ra: Run, rb: Run, tols: dict[str, Tolerance]) -> str:
    """One matched pair's rows and regressions; returns how its scenarios differ ("")."""
    doc_a, doc_b = scenario_doc(ra.dir, ra.result), scenario_doc(rb.dir, rb.result)
    va, vb = _verdict(ra), _verdict(rb)
    if va == "pass" and vb != "pass":
        c.regressions.append(f"{label}: verdict pass -> {vb}")
    gated = {_BY_CRITERION[k].column for k in {*judged_by(doc_a), *judged_by(doc_b)}
             if k in _BY_CRITERION}
    ma, mb = _metrics(ra), _metrics(rb)
    for m in METRICS:
        a, b = _num(ma.get(m.column)), _num(mb.get(m.column))
        if a is None and b is None:
            continue
        tol = tols.get(m.column) or (tols.get(ALL, DEFAULT) if m.column in gated else None)
        if a is None or b is None:
            c.rows.append(Row(label, m.column, a, b, "only in A" if b is None else "only in B"))
            continue
        status = _status(_DIRECTION[m.column], b - a, a, tol)
        c.rows.append(Row(label, m.column, a, b, status, str(tol) if tol else ""))
        if status == "regression":
            rel = f", {(b - a) / abs(a):+.1%}" if a else ""
            c.regressions.append(f"{label}: {m.column} {a:.6g} -> {b:.6g} ({b - a:+.3g}{rel}; "
                                 f"tolerance {tol})")
    return "; ".join(differences(doc_a, doc_b))


def compare(a: Side, b: Side, tols: dict[str, Tolerance] | None = None) -> Comparison:
    """Every matched case's metric rows, the notes (what differs, what is unmatched) and the
    regressions."""
    if a.kind != b.kind:
        raise StoreError(f"compare: A is a {a.kind} and B a {b.kind}: compare a run with a "
                         "run, a campaign with a campaign")
    tols = tols or {}
    c = Comparison(a, b)
    if a.kind == "run":
        (ra,), (rb,) = a.runs.values(), b.runs.values()
        if a.name != b.name:
            c.notes.append(f"different scenarios: A is {a.name}, B is {b.name}")
        pairs = [("-", ra, rb)]
    else:
        if a.name != b.name:
            c.notes.append(f"different campaigns: A is {a.name}, B is {b.name}")
        only_a = [i for i in a.runs if i not in b.runs]
        only_b = [i for i in b.runs if i not in a.runs]
        for side, ids in (("A", only_a), ("B", only_b)):
            if ids:
                shown = ", ".join(ids[:10]) + (f" and {len(ids) - 10} more" if len(ids) > 10
                                               else "")
                c.notes.append(f"only in {side} (not compared): {shown}")
        pairs = [(i, a.runs[i], b.runs[i]) for i in a.runs if i in b.runs]
    differ: dict[str, list[str]] = {}
    for label, ra, rb in pairs:
        diff = _case(c, label, ra, rb, tols)
        if diff:
            differ.setdefault(diff, []).append(label)
    for diff, labels in differ.items():
        which = "" if a.kind == "run" else (
            "every case" if len(labels) == len(pairs) else
            f"{len(labels)} case(s) ({', '.join(labels[:5])}{', ...' if len(labels) > 5 else ''})")
        c.notes.append(f"the scenarios differ{' in ' + which if which else ''}: {diff}")
    c.matched = len(pairs)
    return c
