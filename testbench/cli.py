"""`hilbench`: the command line. Errors a user can fix become one clear message and exit 2."""

from __future__ import annotations

import argparse
import importlib
import sys
from importlib import metadata

from hil.errors import ConfigError, HilError
from testbench.commands import SUBCOMMANDS
from testbench.commands.run import summary_table

__all__ = ["build_parser", "main", "summary_table"]

EXIT_FAIL, EXIT_USAGE = 1, 2


def _version() -> str:
    try:
        return metadata.version("hilbench")
    except metadata.PackageNotFoundError:  # a source tree without an install
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hilbench", description="FMU co-simulation and HIL "
                                 "testbench for vehicle controllers")
    ap.add_argument("--version", action="version", version=f"hilbench {_version()}",
                    help="print the version and exit")
    sub = ap.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(name).register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.fn(args)
    except ConfigError as exc:
        print("hilbench: configuration error:\n  " + "\n  ".join(map(str, exc.problems)),
              file=sys.stderr)
        return EXIT_USAGE
    except HilError as exc:
        print(f"hilbench: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("hilbench: interrupted", file=sys.stderr)
        return EXIT_FAIL
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return EXIT_FAIL


if __name__ == "__main__":
    sys.exit(main())
