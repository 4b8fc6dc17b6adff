"""The command line the campaign table scripts share: a campaign's --out folder in, a
Markdown table on stdout, the rows also as JSON on request.

Why: each table script (``field_robot_faults.py``, ``tricopter_table2.py``) parsed the same
arguments, refused a folder without runs in one line and printed the same way; only how a
script makes its rows and draws its table are its own. The scripts run as files
(``.venv/bin/python campaigns/X.py``), so they import this module as ``table_cli``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

__all__ = ["Rows", "case_dirs", "table_main"]

Rows = dict[str, dict]


def case_dirs(out: Path) -> dict[str, Path]:
    """Each run folder below a campaign's --out, by its name (the case id)."""
    return {p.parent.name: p.parent for p in sorted(out.glob("**/result.json"))}


def table_main(doc: str, rows: Callable[[Path], Rows], table: Callable[[Rows], str],
               missing: Callable[[Path], str | None], argv: list[str] | None = None,
               json_indent: int = 2) -> int:
    """Parse ``out [--json FILE]``, print ``table(rows(out))``, write the rows as JSON.

    ``missing(out)`` is the one line to print (exit 2) when ``out`` holds nothing to read,
    else None; ``doc``'s first line is the --help description."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("out", type=Path, help="the campaign's --out folder")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON")
    args = ap.parse_args(argv)
    problem = missing(args.out)
    if problem is not None:
        print(problem, file=sys.stderr)
        return 2
    r = rows(args.out)
    print(table(r))
    if args.json:
        try:
            args.json.write_text(json.dumps(r, indent=json_indent))
        except OSError as e:
            print(f"--json {args.json}: cannot write ({e.strerror})", file=sys.stderr)
            return 2
    return 0
