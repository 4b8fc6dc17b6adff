"""`hilbench compare A B [--tolerance METRIC=REL ...]`: metric deltas between two runs or two
campaigns (cases matched by id); exit 1 when B regressed on A beyond the tolerances (rules in
`testbench.store.compare`), 0 when it did not, 2 when A or B is not a run or campaign folder
or a tolerance is malformed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from testbench.store.compare import Comparison

EXIT_OK, EXIT_REGRESSION = 0, 1


def _v(x: float | None) -> str:
    return "-" if x is None else f"{x:.6g}"


def report_text(c: Comparison, show_all: bool = False) -> str:
    from testbench.commands.results import table_text

    lines = [f"A: {c.a.kind} {c.a.name} ({c.a.path})", f"B: {c.b.kind} {c.b.name} ({c.b.path})"]
    lines += [f"  note: {n}" for n in c.notes]
    rows = [r for r in c.rows if show_all or r.status != "same"]
    single = c.a.kind == "run"
    head = ([] if single else ["case"]) + ["metric", "A", "B", "delta", "change", "status",
                                            "tolerance"]
    body = [([] if single else [r.case]) + [
        r.metric, _v(r.a), _v(r.b), "-" if r.delta is None else f"{r.delta:+.3g}",
        "-" if r.relative is None else f"{r.relative:+.1%}",
        r.status.upper() if r.status == "regression" else r.status, r.tolerance or "-"]
        for r in rows]
    if body:
        lines += ["  " + x for x in table_text(head, body).splitlines()]
    same = sum(1 for r in c.rows if r.status == "same")
    if same and not show_all:
        lines.append(f"  ({same} unchanged metric value(s) not shown: --all shows them)")
    lines += [f"  REGRESSION {r}" for r in c.regressions]
    lines.append(f"  {c.matched} case(s) compared: "
                 + (f"{len(c.regressions)} regression(s)" if c.regressions else "no regression"))
    return "\n".join(lines)


def as_json(c: Comparison) -> dict:
    return {"a": {"kind": c.a.kind, "name": c.a.name, "path": str(c.a.path)},
            "b": {"kind": c.b.kind, "name": c.b.name, "path": str(c.b.path)},
            "matched": c.matched, "notes": c.notes, "regressions": c.regressions,
            "rows": [{"case": r.case, "metric": r.metric, "a": r.a, "b": r.b,
                      "delta": r.delta, "relative": r.relative, "status": r.status,
                      "tolerance": r.tolerance or None} for r in c.rows]}


def cmd_compare(args: argparse.Namespace) -> int:
    from testbench.store.compare import compare, load_side, parse_tolerances

    tols = parse_tolerances(args.tolerance)
    c = compare(load_side(Path(args.a)), load_side(Path(args.b)), tols)
    print(json.dumps(as_json(c), indent=1) if args.json else report_text(c, args.all))
    return EXIT_REGRESSION if c.regressions else EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("compare", help="metric deltas between two runs or campaigns; exit 1 "
                       "on a regression beyond the tolerances")
    p.add_argument("a", help="the baseline: a run folder or a campaign folder")
    p.add_argument("b", help="the candidate, of the same kind")
    p.add_argument("--tolerance", nargs="+", metavar="METRIC=REL",
                   help="per metric: a fraction of A's value (rmse_pos_m=0.1), an absolute "
                        "bound (deadline_miss_ratio=abs:0.02) or off; '*=REL' sets the "
                        "default (5 %%) of the metrics the scenario is judged by")
    p.add_argument("--all", action="store_true", help="also list unchanged metrics")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.set_defaults(fn=cmd_compare)
