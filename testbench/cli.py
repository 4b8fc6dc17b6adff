"""`hilbench`: the command line. Errors a user can fix become one clear message and exit 2."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from hil.errors import ConfigError, HilError
from testbench.commands import SUBCOMMANDS
from testbench.commands.run import summary_table

__all__ = ["build_parser", "main", "summary_table"]

EXIT_FAIL, EXIT_USAGE = 1, 2


def _version() -> str:
    from importlib import metadata  # only for --version: 0.02-0.05 s on every command's start

    try:
        return metadata.version("hilbench")
    except metadata.PackageNotFoundError:  # a source tree without an install
        return "unknown"


class _VersionAction(argparse.Action):
    """argparse's `version` action with the version looked up only when it is asked for."""

    def __init__(self, option_strings: list[str], dest: str = argparse.SUPPRESS,
                 default: str = argparse.SUPPRESS, help: str | None = None) -> None:
        super().__init__(option_strings=option_strings, dest=dest, default=default, nargs=0,
                         help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        parser._print_message(f"hilbench {_version()}\n", sys.stdout)
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hilbench", description="FMU co-simulation and HIL "
                                 "testbench for vehicle controllers")
    ap.add_argument("--version", action=_VersionAction, help="print the version and exit")
    sub = ap.add_subparsers(dest="command", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(name).register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    """The command line; `argv` None: this process's own arguments, and for `hilbench run`
    the process ends as soon as its output is out (`_exit_now`)."""
    args = build_parser().parse_args(argv)
    code = _main(args)
    if argv is None and args.command == "run":
        _exit_now(code)
    return code


def _exit_now(code: int) -> None:
    """End a `hilbench run` process without the interpreter's finalisation (0.03-0.1 s of
    tearing down some 400 modules, on the way from result.json to the exit). Safe here: the
    worker is reaped and has written everything, the controller is stopped, and this process
    keeps no file of its own open; its output is flushed first (a closed pipe: exit 1)."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (BrokenPipeError, ValueError):  # a reader gone (`| head`), or stderr closed
        code = code or EXIT_FAIL
    os._exit(code)


def _main(args: argparse.Namespace) -> int:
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
