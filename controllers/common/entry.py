"""The part every MAVLink controller's ``__main__`` shares: the link arguments, and building
the controller and its endpoint so that a bad argument is one line on stderr and exit 2.

Why one helper: each vehicle's entry point repeated the same parser lines and the same
try/except around the endpoint; the error contract (exit 2, no traceback) is the house's
rule, so it is kept in one place.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from hil.errors import HilError
from hil.transports.mavlink.endpoint import ControllerEndpoint

# a command of None: nothing sent this sample (send-on-event), as hil.endpoint.StepFn says
Step = Callable[[float, dict[str, float]], tuple[dict[str, float] | None, dict]]


def mavlink_parser(prog: str, doc: str | None, period: float) -> argparse.ArgumentParser:
    """A parser with --link, --binding, --period (default ``period``) and --idle-timeout."""
    ap = argparse.ArgumentParser(prog=prog, description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--link", required=True, help="plant address, udp:HOST:PORT")
    ap.add_argument("--binding", required=True, help="the plant's binding file")
    ap.add_argument("--period", type=float, default=period, help="sample period, s")
    ap.add_argument("--idle-timeout", type=float, default=30.0)
    return ap


def serve_mavlink(prog: str, args: argparse.Namespace, make_step: Callable[[], Step]) -> int:
    """Build the step function and the endpoint, then serve until the plant ends the run;
    a ValueError, OSError or HilError while building is one line on stderr and exit 2."""
    try:
        step = make_step()
        endpoint = ControllerEndpoint(args.link, args.binding, args.idle_timeout)
    except (ValueError, OSError, HilError) as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    return endpoint.serve(step)
