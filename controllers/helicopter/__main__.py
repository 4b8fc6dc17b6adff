"""Process entry point: the helicopter ENMPC (paper 002) as its own OS process over MAVLink.

    python -m controllers.helicopter --link udp:127.0.0.1:14560 \\
        --binding fmus/helicopter/binding.toml --mode dobc --case square [--dob-on 25]

Commands go out on HIL_ACTUATOR_CONTROLS channels 0-3 (d_lat, d_lon, d_col, d_ped); the
telemetry (NAMED_VALUE_FLOAT) carries the prefiltered reference (ref_x ... ref_psi, which
the testbench's tracking metrics read), the observer's force estimate and the evaluation time.
"""

from __future__ import annotations

import argparse
import sys

from controllers.helicopter.references import command
from controllers.helicopter.runtime import MODES, HeliController
from hil.errors import HilError
from hil.transports.mavlink.endpoint import ControllerEndpoint

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="controllers.helicopter", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--link", required=True, help="plant address, udp:HOST:PORT")
    ap.add_argument("--binding", required=True, help="the plant's binding file")
    ap.add_argument("--period", type=float, default=0.01, help="sample period h, s")
    ap.add_argument("--mode", choices=MODES, default="dobc")
    ap.add_argument("--case", default="square", help="square | hover | pirouette [:k=v,...]")
    ap.add_argument("--dob-on", type=float, default=0.0, help="observer switched on at, s")
    ap.add_argument("--wn", type=float, default=1.0, help="prefilter natural frequency, rad/s")
    ap.add_argument("--zeta", type=float, default=1.0, help="prefilter damping")
    ap.add_argument("--l2", type=float, help="torque observer rate, 1/s (default: Table 1's 20;"
                    " 5 for --mode nmpc)")
    ap.add_argument("--idle-timeout", type=float, default=30.0)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Serve the link until the plant ends the run; 2 (one line) on a bad argument."""
    args = _parser().parse_args(argv)
    try:
        ctrl = HeliController(args.mode, command(args.case), h=args.period,
                              dob_on=args.dob_on, wn=args.wn, zeta=args.zeta, l2=args.l2)
        endpoint = ControllerEndpoint(args.link, args.binding, args.idle_timeout)
    except (ValueError, OSError, HilError) as exc:
        print(f"controllers.helicopter: {exc}", file=sys.stderr)
        return 2
    return endpoint.serve(ctrl.make_step)


if __name__ == "__main__":
    sys.exit(main())
