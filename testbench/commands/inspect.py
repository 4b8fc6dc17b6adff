"""`hilbench inspect FMU`: what an FMU offers, as a table or JSON, and a starter binding."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

EXIT_OK = 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from hil.fmu.inspect import binding_template, format_table, inspect_fmu

    info = inspect_fmu(args.fmu)
    if args.json:
        print(json.dumps(info, indent=2))
    else:
        causalities = set(args.causality) if args.causality else None
        print(format_table(info, causalities))
    if args.binding_template:
        out = Path(args.binding_template)
        fmu = Path(args.fmu).resolve()
        try:
            ref = str(fmu.relative_to(out.resolve().parent))
        except ValueError:
            ref = str(fmu)
        out.write_text(binding_template(info, ref))
        if not args.json:
            print(f"\nbinding template written to {out}")
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("inspect", help="show an FMU's interfaces and variables; write a "
                       "starter binding")
    p.add_argument("fmu", help="the .fmu file")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument("--causality", action="append",
                   choices=("input", "output", "parameter", "local", "independent",
                            "calculatedParameter", "structuralParameter"),
                   help="show only variables of this causality (repeatable)")
    p.add_argument("--binding-template", metavar="FILE",
                   help="write a starter binding with every input and output to FILE")
    p.set_defaults(fn=cmd_inspect)
