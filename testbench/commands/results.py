"""`hilbench results add DIR...` and `hilbench results query "SQL" [--json]`: the results
store, one DuckDB file (default runs/results.duckdb, or $HILBENCH_RESULTS, or --store).

Exit 0 on success; 2 when a folder holds no run or campaign, a file is broken, the store
cannot be opened or the SQL is wrong (one line).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

EXIT_OK = 0
STORE_HELP = ("the results store, a DuckDB file (default: $HILBENCH_RESULTS, else "
              "runs/results.duckdb)")


def _cell(v: object) -> str:
    if v is None:
        return ""
    return f"{v:.6g}" if isinstance(v, float) else str(v)


def table_text(columns: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """Rows as an aligned plain-text table with a header."""
    cells = [list(columns), *([_cell(v) for v in r] for r in rows)]
    widths = [max(len(c[i]) for c in cells) for i in range(len(columns))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
             for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def cmd_add(args: argparse.Namespace) -> int:
    from testbench.store.collect import find
    from testbench.store.db import add, connect, store_path

    campaigns, runs = find([Path(d) for d in args.dirs])
    path = store_path(args.store)
    con = connect(path)
    try:
        n = add(con, campaigns, runs)
    finally:
        con.close()
    print(f"  added {n['runs']} run(s) ({n['campaigns']} campaign(s)); replaced "
          f"{n['replaced']} already there; {n['total']} run(s) in {path}")
    return EXIT_OK


def cmd_query(args: argparse.Namespace) -> int:
    from testbench.store.db import connect, query, store_path

    con = connect(store_path(args.store), read_only=True)
    try:
        columns, rows = query(con, args.sql)
    finally:
        con.close()
    if args.json:
        print(json.dumps([dict(zip(columns, r, strict=True)) for r in rows], default=str,
                         indent=1))
    elif columns:
        print(table_text(columns, rows))
        print(f"({len(rows)} row{'s' if len(rows) != 1 else ''})")
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("results", help="the results store: add runs and campaigns, query "
                       "them with SQL (DuckDB)")
    verbs = p.add_subparsers(dest="verb", required=True)
    a = verbs.add_parser("add", help="add (or refresh) run and campaign folders")
    a.add_argument("dirs", nargs="+", metavar="DIR",
                   help="a run folder (result.json), a campaign folder (summary.json), or a "
                        "folder holding either")
    a.add_argument("--store", metavar="PATH", help=STORE_HELP)
    a.set_defaults(fn=cmd_add)
    q = verbs.add_parser("query", help="run one SQL statement and print its rows")
    q.add_argument("sql", help='e.g. "SELECT case_id, verdict, rmse_pos_m FROM runs"')
    q.add_argument("--json", action="store_true", help="print the rows as JSON objects")
    q.add_argument("--store", metavar="PATH", help=STORE_HELP)
    q.set_defaults(fn=cmd_query)
