"""ROV docking controllers (shared/seeds/003): min-snap Bezier corridor trajectory, horizontal
NMPC with a Lyapunov contraction constraint, backstepping baseline, WOA-tuned depth PID."""

from controllers.rov.backstepping import BacksteppingController, BscSettings
from controllers.rov.depth_pid import DepthPid, DepthPidSettings
from controllers.rov.nmpc import NmpcSettings, RovNMPC
from controllers.rov.trajectory import DockingPlanner, RecedingTrajectory, TrajectorySettings

__all__ = [
    "BacksteppingController", "BscSettings", "DepthPid", "DepthPidSettings", "DockingPlanner",
    "NmpcSettings", "RecedingTrajectory", "RovNMPC", "TrajectorySettings",
]
