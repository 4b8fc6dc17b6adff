"""`hilbench report DIR`: rebuild report.html and junit.xml of a campaign without rerunning."""

from __future__ import annotations

import argparse
from pathlib import Path


def cmd_report(args: argparse.Namespace) -> int:
    from testbench.campaign.junit import write_junit
    from testbench.campaign.report import build_report, load_summary

    out = Path(args.dir)
    summary = load_summary(out)
    write_junit(summary, out / "junit.xml")
    print(f"  report: {build_report(out, summary, jobs=args.j)}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("report", help="rebuild a campaign's report.html from its results")
    p.add_argument("dir", help="the campaign's output folder (with summary.json)")
    p.add_argument("-j", type=int, help="processes for the case pages (default: cpu count)")
    p.set_defaults(fn=cmd_report)
