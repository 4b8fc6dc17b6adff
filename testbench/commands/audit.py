"""`hilbench audit LOG.mcap [--json OUT] [--plots DIR]`: the timing audit of a run's log.

Exit 0 when the log was audited (also a truncated or damaged one: the report says what was
skipped), 2 when the file is missing or not an MCAP log (one line, through the CLI's
HilError handling).
"""

from __future__ import annotations

import argparse
from pathlib import Path

EXIT_OK = 0


def cmd_audit(args: argparse.Namespace) -> int:
    from testbench.audit.core import audit_log
    from testbench.audit.report import format_table, write_json

    audit = audit_log(Path(args.log))
    print(format_table(audit.report))
    if args.json:
        write_json(audit.report, Path(args.json))
        print(f"json: {args.json}")
    if args.plots:
        from testbench.audit.plots import write_plots

        for path in write_plots(audit, Path(args.plots)):
            print(f"plot: {path}")
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("audit", help="timing audit of a run log (latency, jitter, loss, ...)")
    p.add_argument("log", help="the run's log.mcap")
    p.add_argument("--json", metavar="OUT", help="also write the report as JSON to OUT")
    p.add_argument("--plots", metavar="DIR", help="write PNG plots into DIR")
    p.set_defaults(fn=cmd_audit)
