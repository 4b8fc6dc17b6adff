"""The hovercraft NMPC behind the loopback transport, as its own OS process."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from controllers.hovercraft.model import load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from controllers.references import reference
from tests.transports.loopback.endpoint import LoopbackEndpoint

STATE = ("x", "y", "psi", "u", "v", "r")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--link", required=True)
    ap.add_argument("--binding")
    ap.add_argument("--period", type=float, default=0.1)
    args = ap.parse_args()
    nmpc = HovercraftNMPC(NmpcSettings(h=args.period), load_params(), reference("case1"))

    def step(t: float, signals: dict[str, float]) -> tuple[dict, dict]:
        u, info = nmpc.make_step(t, np.array([signals[k] for k in STATE]))
        return {"tau_u": float(u[0]), "tau_r": float(u[1])}, {"solve_ms": info["solve_ms"]}

    return LoopbackEndpoint(args.link, idle_timeout=5.0).serve(step)


if __name__ == "__main__":
    sys.exit(main())
