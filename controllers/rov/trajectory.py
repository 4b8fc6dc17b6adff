"""Docking reference: min-snap Bezier plans in the corridor, regenerated in receding fashion.

Planner (paper Sec. 3, Eq. (25)), per plan from a start state to the docking station at a
fixed arrival time t_dock:

1. Time allocation (the paper does not say how): the remaining time split into equal
   segments.
2. x first, bounded only by the obstacle-free box. The corridor boxes of y, z and psi then
   come from the x control points' hull of each segment (the x-range the segment can cover),
   sized at its end nearest the station (``DockingCorridor.boxes``); so every point of the
   segment is inside the view cone. The first box is widened to contain the start point
   (the ROV must start where it is).
3. y, z, psi with those boxes. If that QP is infeasible the boxes are dropped (and the plan
   is flagged ``corridor_relaxed``), if that fails too the previous plan is kept.

Receding (paper Sec. 4.2, Algorithm 1): a new plan every T_g = M * N * delta (M = 5 prediction
horizons of N = 5 samples of 10 ms: every 0.25 s), from the measured position and heading
(Algorithm 1 step 3) and the previous plan's velocity, acceleration and jerk at that time
(they are not measured, and keeping them makes the reference's derivatives continuous).
No re-plan within ``min_replan_horizon`` of the arrival (the QP degenerates as the time left
goes to zero); after the arrival the reference holds the docking pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.rov.bezier import BezierQP, BezierSettings, PiecewiseBezier
from controllers.rov.corridor import CorridorSettings, DockingCorridor

DOCK_POSE = (0.0, 0.0, 0.0, 0.0)  # station at the NED origin, heading north


@dataclass(frozen=True)
class TrajectorySettings:
    """Receding re-planning: period M * N * delta and the arrival time (paper Sec. 4.2, 5)."""

    delta: float = 0.01
    N: int = 5
    M: int = 5
    t_dock: float = 40.0
    min_replan_horizon: float = 2.0
    start_from: str = "measured"
    dock_pose: tuple[float, float, float, float] = DOCK_POSE

    def __post_init__(self) -> None:
        problems = []
        if not self.delta > 0.0:
            problems.append(f"delta must be > 0, got {self.delta!r}")
        for name in ("N", "M"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                problems.append(f"{name} must be an integer >= 1, got {v!r}")
        if not self.t_dock > 0.0:
            problems.append(f"t_dock must be > 0, got {self.t_dock!r}")
        if not self.min_replan_horizon >= 0.0:
            problems.append(f"min_replan_horizon must be >= 0, got {self.min_replan_horizon!r}")
        if self.start_from not in ("measured", "plan"):
            problems.append(f"start_from must be 'measured' or 'plan', got {self.start_from!r}")
        if len(self.dock_pose) != 4:
            problems.append(f"dock_pose must have 4 entries, got {self.dock_pose!r}")
        if problems:
            raise ValueError("invalid TrajectorySettings: " + "; ".join(problems))

    @property
    def period(self) -> float:
        """T_g = M * T_p = M * N * delta."""
        return self.M * self.N * self.delta



@dataclass
class Plan:
    """One solved plan: the curve, the corridor boxes it was solved in, and flags."""

    curve: PiecewiseBezier
    boxes: np.ndarray  # (m, 4, 2)
    corridor_relaxed: bool = False


class DockingPlanner:
    """One min-snap plan from a start state (4 axes x [pos, vel, acc, jerk]) to the station."""

    def __init__(
        self,
        bezier: BezierSettings | None = None,
        corridor: CorridorSettings | None = None,
    ) -> None:
        self.bezier_settings = bezier or BezierSettings()
        self.corridor = DockingCorridor(corridor)
        self._qp = BezierQP(self.bezier_settings)

    def plan(
        self,
        t0: float,
        t_end: float,
        start: np.ndarray,
        end: np.ndarray | None = None,
        waypoints: np.ndarray | None = None,
    ) -> Plan | None:
        """Plan over [t0, t_end]; ``start`` (4, 4) rows = axes, cols = derivative 0..3.

        ``end``: (4,) pose at rest (default the station). ``waypoints``: (m - 1, 4) poses at the
        segment junctions (NaN = free). Returns None when no feasible plan was found.
        """
        m = self.bezier_settings.n_segments
        start = np.asarray(start, dtype=float)
        end_pose = np.asarray(DOCK_POSE if end is None else end, dtype=float)
        if not t_end > t0:
            raise ValueError(f"t_end must be after t0, got {t0} -> {t_end}")
        dur = np.full(m, (t_end - t0) / m)
        fb = np.array(self.corridor.settings.free_box)
        wp = np.full((m - 1, 4), np.nan) if waypoints is None else np.asarray(waypoints, float)
        end4 = np.zeros((4, 4))
        end4[:, 0] = end_pose
        cx, ok = self._qp.solve(dur, start[0], end4[0], np.tile(fb[0], (m, 1)), wp[:, 0])
        if not ok:
            return None
        x_ranges = np.stack([cx.min(axis=1), cx.max(axis=1)], axis=1)
        psi_span = (float(start[3, 0]), float(end_pose[3]))
        boxes = self.corridor.boxes(x_ranges, psi_span)
        for ax in range(1, 4):  # the first box must hold the start, the last the end
            boxes[0, ax, 0] = min(boxes[0, ax, 0], start[ax, 0])
            boxes[0, ax, 1] = max(boxes[0, ax, 1], start[ax, 0])
            boxes[-1, ax, 0] = min(boxes[-1, ax, 0], end_pose[ax])
            boxes[-1, ax, 1] = max(boxes[-1, ax, 1], end_pose[ax])
        ctrl = np.zeros((4, m, self.bezier_settings.order + 1))
        ctrl[0] = cx
        relaxed = False
        for ax in range(1, 4):
            c, ok = self._qp.solve(dur, start[ax], end4[ax], boxes[:, ax, :], wp[:, ax])
            if not ok:
                relaxed = True
                c, ok = self._qp.solve(dur, start[ax], end4[ax], None, wp[:, ax])
                if not ok:
                    return None
            ctrl[ax] = c
        return Plan(PiecewiseBezier(t0, dur, ctrl), boxes, relaxed)


class RecedingTrajectory:
    """The docking reference a controller reads; ``update`` re-plans on the T_g grid.

    ``sample(t)`` gives (pos, vel, acc, jerk), each (len(t), 4) over axes x, y, z, psi, from
    the current plan (held at the last plan's end pose after it).
    """

    def __init__(
        self,
        settings: TrajectorySettings | None = None,
        planner: DockingPlanner | None = None,
    ) -> None:
        self.settings = settings or TrajectorySettings()
        self.planner = planner or DockingPlanner()
        self.plan: Plan | None = None
        self.history: list[Plan] = []
        self.n_replans = 0
        self.n_failed = 0
        self._next = 0  # index i of the next re-plan time i * T_g
        self._memo: tuple[PiecewiseBezier, float, tuple[np.ndarray, ...]] | None = None

    def reset(self) -> None:
        self.plan = None
        self.history.clear()
        self.n_replans = self.n_failed = 0
        self._next = 0

    def start(self, t0: float, eta0: np.ndarray) -> None:
        """First plan from pose eta0 = [x, y, z, psi] at rest."""
        st = np.zeros((4, 4))
        st[:, 0] = np.asarray(eta0, dtype=float)
        self._replan(t0, st, force=True)
        self._next = math.floor(t0 / self.settings.period + 1e-9) + 1

    def update(self, t: float, eta: np.ndarray) -> bool:
        """Re-plan if t reached the next T_g grid point; True if a new plan was made."""
        s = self.settings
        if self.plan is None:
            self.start(t, eta)
            return True
        t_grid = self._next * s.period
        if t < t_grid - 1e-9:
            return False
        self._next = math.floor(t / s.period + 1e-9) + 1
        if s.t_dock - t < s.min_replan_horizon:
            return False
        st = np.stack([v[0] for v in self.plan.curve.evaluate_levels(t)], axis=1)
        if s.start_from == "measured":
            st[:, 0] = np.asarray(eta, dtype=float)
        return self._replan(t, st)

    def _replan(self, t: float, start: np.ndarray, force: bool = False) -> bool:
        new = self.planner.plan(t, self.settings.t_dock, start,
                                end=np.asarray(self.settings.dock_pose))
        self.n_replans += 1
        if new is None:
            self.n_failed += 1
            if force:
                raise RuntimeError(f"no feasible docking plan from {start[:, 0]} at t = {t}")
            return False
        self.plan = new
        self.history.append(new)
        return True

    def sample(self, t: float | np.ndarray) -> tuple[np.ndarray, ...]:
        """(pos, vel, acc, jerk) at times t, each (len(t), 4)."""
        if self.plan is None:
            raise RuntimeError("trajectory not started: call start() or update() first")
        c = self.plan.curve
        if not isinstance(t, float):
            return c.evaluate_levels(t)
        # one sample asks for the same scalar t twice (the controller's reference and the
        # NMPC's contraction row): the second gets copies of the first's values
        memo = self._memo
        if memo is None or memo[0] is not c or memo[1] != t:
            memo = self._memo = (c, t, c.evaluate_levels(t))
        return tuple(a.copy() for a in memo[2])
