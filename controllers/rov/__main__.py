"""Process entry point: the ROV docking controllers as their own OS process speaking CAN.

    python -m controllers.rov --controller nmpc|bsc --link can:udp_multicast:G:P \\
        --binding fmus/rov/binding.toml [--scenario docking|trajectory] [--period 0.01]

Per SYNC, as `controllers/rov/simulate.py` does offline: the receding min-snap trajectory
re-plans from the measured pose on its T_g grid, the horizontal controller (the paper's
NMPC, or the backstepping baseline BSC) sets T1..T4, and the WOA-tuned depth PID (gains from
`controllers/rov/depth_pid_gains.toml`, or --depth-gains) sets T5 = T6 (`--depth bsc` lets
the BSC control depth itself, the paper's 4-DOF baseline). The first SYNC's measured pose
starts the trajectory (the plant's start state comes from the scenario's parameters, e.g.
x0 = -8 for the docking run, -10 for the trajectory run); `--scenario` only sets the
default arrival time and warns when the measured start is far from the paper's.
`python -m controllers.rov_docking` is the old name of this entry point and still works.

Telemetry per sample: solve_ms, status (0 OK, 1 MAX_ITER, 2 INFEASIBLE, 3 SOLVER_ERROR,
4 FALLBACK; controllers/common/status.py), iters, and the reference point the controllers used
(ref_x, ref_y, ref_z, ref_psi) in the CTRL_REF frames: the bench's tracking metrics compare the
plant with it.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from controllers.common.status import rov_code
from controllers.rov.backstepping import BacksteppingController, BscSettings
from controllers.rov.depth_pid import DepthPid, DepthPidSettings
from controllers.rov.model import load_params
from controllers.rov.nmpc import NmpcSettings, RovNMPC
from controllers.rov.simulate import PAPER_START_DOCKING, PAPER_START_TRAJECTORY
from controllers.rov.trajectory import RecedingTrajectory, TrajectorySettings
from hil.errors import HilError
from hil.transports.can.endpoint import CanControllerEndpoint

STATE = ("x", "y", "z", "psi", "u", "v", "w", "r")
THRUSTERS = tuple(f"thrust_{i}" for i in range(1, 7))
STARTS = {"docking": PAPER_START_DOCKING, "trajectory": PAPER_START_TRAJECTORY}
START_WARN_M = 0.5


class DockingController:
    """Trajectory + horizontal controller + depth PID: one `step(t, signals)` per SYNC."""

    def __init__(self, controller: str, period: float, t_dock: float, depth: str = "pid",
                 depth_gains: Path | None = None, solver: str = "rti",
                 expected_start: tuple[float, ...] | None = None) -> None:
        params = load_params()
        self.traj = RecedingTrajectory(TrajectorySettings(delta=period, t_dock=t_dock))
        if controller == "nmpc":
            if depth != "pid":
                raise ValueError("the NMPC is horizontal only: --depth must be 'pid'")
            self.horizontal = RovNMPC(NmpcSettings(delta=period, solver=solver), params,
                                      self.traj)
        elif controller == "bsc":
            dofs = "horizontal" if depth == "pid" else "4dof"
            self.horizontal = BacksteppingController(BscSettings(dofs=dofs), params, self.traj)
        else:
            raise ValueError(f"--controller must be 'nmpc' or 'bsc', got {controller!r}")
        self.depth = (DepthPid(DepthPidSettings.from_file(depth_gains, dt=period), params)
                      if depth == "pid" else None)
        self.expected_start = expected_start
        self.started = False

    def step(self, t: float, signals: dict[str, float]) -> tuple[dict[str, float], dict]:
        """Thruster commands and telemetry for one SYNC's measured state."""
        x = np.array([signals[k] for k in STATE], dtype=float)
        if not self.started:
            self._check_start(x)
            self.traj.reset()
            self.traj.start(t, x[:4])
            self.started = True
        else:
            self.traj.update(t, x[:4])
        pos, vel, _, _ = self.traj.sample(t)
        uh, info = self.horizontal.make_step(t, x)
        u = np.zeros(len(THRUSTERS))
        u[: len(uh)] = uh
        if self.depth is not None:
            u[4:] = self.depth.make_step(x[2], x[6], pos[0, 2], vel[0, 2])
        telemetry = {"solve_ms": float(info.get("solve_ms", 0.0)),
                     "status": rov_code(info), "iters": float(info.get("iters", 0)),
                     "ref_x": float(pos[0, 0]), "ref_y": float(pos[0, 1]),
                     "ref_z": float(pos[0, 2]), "ref_psi": float(pos[0, 3])}
        return dict(zip(THRUSTERS, (float(v) for v in u), strict=True)), telemetry

    def _check_start(self, x: np.ndarray) -> None:
        if self.expected_start is None:
            return
        d = math.dist(x[:3], self.expected_start[:3])
        if d > START_WARN_M:
            print(f"controllers.rov: the measured start {np.round(x[:4], 3).tolist()} is "
                  f"{d:.2f} m from the scenario's paper start {list(self.expected_start)}; "
                  "planning from the measured pose", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Serve the CAN bus until the plant ends the run; 2 (one line) on a bad argument."""
    ap = argparse.ArgumentParser(prog="controllers.rov", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", choices=("nmpc", "bsc"), default="nmpc")
    ap.add_argument("--link", required=True, help="CAN bus, can:udp_multicast:GROUP:PORT")
    ap.add_argument("--binding", required=True, help="the plant's CAN binding file")
    ap.add_argument("--period", type=float, default=0.01, help="control period delta, s")
    ap.add_argument("--scenario", choices=tuple(STARTS), default="docking",
                    help="the paper's run: sets the expected start (a warning only)")
    ap.add_argument("--t-dock", type=float, default=50.0,
                    help="planned arrival at the station, s (the paper's 60 s run: 50)")
    ap.add_argument("--depth", choices=("pid", "bsc"), default="pid",
                    help="pid: the WOA-tuned depth PID; bsc: the BSC's own 4-DOF law")
    ap.add_argument("--depth-gains", type=Path, default=None,
                    help="TOML of the WOA tuning command (default the shipped gains)")
    ap.add_argument("--solver", choices=("rti", "ipopt"), default="rti", help="NMPC solver")
    ap.add_argument("--idle-timeout", type=float, default=30.0)
    args = ap.parse_args(argv)
    try:
        ctrl = DockingController(args.controller, args.period, args.t_dock, args.depth,
                                 args.depth_gains, args.solver, STARTS[args.scenario])
        endpoint = CanControllerEndpoint(args.link, args.binding, args.idle_timeout,
                                         period=args.period)
    except (ValueError, OSError, KeyError, HilError) as exc:
        print(f"controllers.rov: {exc}", file=sys.stderr)
        return 2
    return endpoint.serve(ctrl.step)


if __name__ == "__main__":
    sys.exit(main())
