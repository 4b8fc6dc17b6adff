"""Process entry point: the hovercraft NMPC as its own OS process speaking MAVLink.

    python -m controllers.hovercraft --link udp:127.0.0.1:14560 \\
        --binding fmus/hovercraft/binding.toml --reference case1 [--solver rti|ipopt]

The testbench starts it with --link, --binding and --period; started by hand against a
waiting testbench (`hilbench run ... --external`) it is the external controller of HIL.
`python -m controllers.hovercraft_nmpc` is the old name of this entry point and still works.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from controllers.common.references import TrajectoryReference, reference
from controllers.common.status import hovercraft_code
from controllers.hovercraft.model import load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from hil.errors import HilError
from hil.transports.mavlink.endpoint import ControllerEndpoint

STATE = ("x", "y", "psi", "u", "v", "r")


def parse_reference(text: str) -> TrajectoryReference:
    """`case1` or `case1:A=3,w=0.2` -> a reference object."""
    name, _, rest = text.partition(":")
    params = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        params[key] = float(value)
    return reference(name, **params)


def main(argv: list[str] | None = None) -> int:
    """Serve the MAVLink link until the plant ends the run; 2 (one line) on a bad argument."""
    ap = argparse.ArgumentParser(prog="controllers.hovercraft", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--link", required=True, help="plant address, udp:HOST:PORT")
    ap.add_argument("--binding", required=True, help="the plant's binding file")
    ap.add_argument("--reference", default="case1", help="case1 | case2 [:key=value,...]")
    ap.add_argument("--period", type=float, default=0.1, help="sample period h, s")
    ap.add_argument("--horizon", type=int, default=8, help="prediction horizon Np")
    ap.add_argument("--solver", choices=("rti", "ipopt"), default="rti")
    ap.add_argument("--idle-timeout", type=float, default=30.0)
    args = ap.parse_args(argv)
    try:
        ref = parse_reference(args.reference)
        settings = NmpcSettings(h=args.period, Np=args.horizon, solver=args.solver)
        nmpc = HovercraftNMPC(settings, load_params(), ref)
        endpoint = ControllerEndpoint(args.link, args.binding, args.idle_timeout)
    except (ValueError, HilError) as exc:
        print(f"controllers.hovercraft: {exc}", file=sys.stderr)
        return 2

    def step(t: float, signals: dict[str, float]) -> tuple[dict[str, float], dict]:
        u, info = nmpc.make_step(t, np.array([signals[k] for k in STATE]))
        code = hovercraft_code(info["status"])  # NAMED_VALUE_FLOAT "status"
        telemetry = {"solve_ms": info["solve_ms"], "status": code, "iters": info["iters"]}
        return {"tau_u": float(u[0]), "tau_r": float(u[1])}, telemetry

    return endpoint.serve(step)


if __name__ == "__main__":
    sys.exit(main())
