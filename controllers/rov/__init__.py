"""ROV docking controllers: min-snap Bezier corridor trajectory, horizontal NMPC with a
Lyapunov contraction constraint, backstepping baseline, WOA-tuned depth PID.

Paper: "Optimization of Trajectory Generation and Tracking Control Method for Autonomous
Underwater Docking" (J. Mar. Sci. Eng., 2024).
"""

from controllers.rov.backstepping import BacksteppingController, BscSettings
from controllers.rov.depth_pid import DepthPid, DepthPidSettings
from controllers.rov.nmpc import NmpcSettings, RovNMPC
from controllers.rov.trajectory import DockingPlanner, RecedingTrajectory, TrajectorySettings

__all__ = [
    "BacksteppingController", "BscSettings", "DepthPid", "DepthPidSettings", "DockingPlanner",
    "NmpcSettings", "RecedingTrajectory", "RovNMPC", "TrajectorySettings",
]
