"""Piecewise Bezier (Bernstein) min-snap trajectories per axis, as a QP (paper Sec. 3.1-3.4).

Segment j of one axis is f_j(t) = B_j((t - t_{j-1}) / s_j), a degree-n Bezier curve with
control points c_j in *position units* over tau in [0, 1] and duration s_j. With that choice:

* the l-th time derivative is s_j^-l times a Bezier curve whose control points are
  n!/(n - l)! Delta^l c_j (the hodograph, Eq. (20)); its value at tau = 0 / 1 is the first /
  last of those points (waypoint and continuity constraints, Eqs. (21)-(22)),
* the curve lies in the convex hull of its control points, so box bounds on the control
  points keep the whole segment in the corridor box (Eq. (24)), and bounds on the hodograph
  points bound velocity and acceleration everywhere on the segment (Eq. (23)),
* the snap cost is s_j^(1 - 2k) c_j' D_k' G_(n-k) D_k c_j with G the Gram matrix of the
  Bernstein basis (exact integral, Eq. (18)-(19)).

The QP (Eq. (25)) per axis: min c' Q c s.t. start/end/junction equalities, continuity of
derivatives 0..3 (position to jerk), hodograph bounds and boxes. The constraint matrix has a
fixed sparsity for a given (segments, order), so one ``casadi.conic`` solver (qpOASES by
default: active set, solutions exact to round-off, which the constraint tests need) is built
once and reused for every axis and every receding re-plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

_QP_SOLVERS = ("qpoases", "qrqp", "osqp", "daqp", "highs")


def _diff_matrix(n: int, order: int) -> np.ndarray:
    """Rows map the n + 1 control points to the order-th hodograph points (tau units)."""
    d = np.eye(n + 1)
    for level in range(order):
        k = n - level  # current degree
        d = k * (d[1:] - d[:-1])
    return d


def _bernstein_gram(d: int) -> np.ndarray:
    """G[i, j] = integral_0^1 b_i^d(tau) b_j^d(tau) dtau for the degree-d Bernstein basis."""
    g = np.zeros((d + 1, d + 1))
    for i in range(d + 1):
        for j in range(d + 1):
            g[i, j] = math.comb(d, i) * math.comb(d, j) / ((2 * d + 1) * math.comb(2 * d, i + j))
    return g


@dataclass(frozen=True)
class BezierSettings:
    """Order, segmentation and the dynamic bounds (paper Sec. 5.1: |v| <= 0.5, |a| <= 0.1).

    order = 7 is the smallest degree for which position..jerk can be set independently at both
    ends of a segment (4 + 4 conditions). ``continuity = 3`` joins segments up to jerk;
    ``cost_derivative = 4`` is minimum snap. ``reg`` adds reg * trace-scale * I to the
    Hessian: the snap cost is only semidefinite (cubics cost nothing).
    """

    order: int = 7
    n_segments: int = 5
    v_max: float = 0.5
    a_max: float = 0.1
    continuity: int = 3
    cost_derivative: int = 4
    qp_solver: str = "qpoases"
    reg: float = 1e-9

    def __post_init__(self) -> None:
        problems = []
        if not (isinstance(self.order, int) and self.order >= 2 * (self.continuity + 1) - 1):
            problems.append(f"order must be an integer >= 2 * (continuity + 1) - 1, got "
                            f"{self.order!r}")
        if not (isinstance(self.n_segments, int) and self.n_segments >= 1):
            problems.append(f"n_segments must be an integer >= 1, got {self.n_segments!r}")
        for name in ("v_max", "a_max"):
            if not getattr(self, name) > 0.0:
                problems.append(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not (isinstance(self.continuity, int) and 0 <= self.continuity <= 3):
            problems.append(f"continuity must be an integer in 0..3, got {self.continuity!r}")
        if not (isinstance(self.cost_derivative, int) and 1 <= self.cost_derivative):
            problems.append(f"cost_derivative must be an integer >= 1, got "
                            f"{self.cost_derivative!r}")
        if self.qp_solver not in _QP_SOLVERS:
            problems.append(f"qp_solver must be one of {_QP_SOLVERS}, got {self.qp_solver!r}")
        if not self.reg >= 0.0:
            problems.append(f"reg must be >= 0, got {self.reg!r}")
        if problems:
            raise ValueError("invalid BezierSettings: " + "; ".join(problems))



class PiecewiseBezier:
    """A multi-axis piecewise Bezier curve: control points (axes, m, n + 1), durations (m,)."""

    def __init__(self, t0: float, durations: np.ndarray, ctrl: np.ndarray) -> None:
        self.t0 = float(t0)
        self.durations = np.asarray(durations, dtype=float)
        self.ctrl = np.asarray(ctrl, dtype=float)
        self.breaks = self.t0 + np.concatenate(([0.0], np.cumsum(self.durations)))
        n = self.ctrl.shape[2] - 1
        self._hodo = [_diff_matrix(n, lv) for lv in range(min(n, 4) + 1)]
        # hodograph points per level, made on first use: a controller evaluates the same
        # curve 12 times per sample (4 levels, 3 callers) until the next re-plan
        self._hodo_pts: dict[int, np.ndarray] = {}
        self._combs = {d: np.array([[float(math.comb(d, i))] for i in range(d + 1)])
                       for d in range(n + 1)}

    @property
    def t_end(self) -> float:
        return float(self.breaks[-1])

    def hodograph(self, level: int) -> np.ndarray:
        """Control points of the level-th time derivative, shape (axes, m, n + 1 - level)."""
        pts = self._hodo_pts.get(level)
        if pts is None:
            pts = np.einsum("rk,amk->amr", self._hodo[level], self.ctrl)
            pts = pts / self.durations[None, :, None] ** level
            pts.flags.writeable = False  # shared by every later call
            self._hodo_pts[level] = pts
        return pts

    def evaluate(self, t: float | np.ndarray, level: int = 0) -> np.ndarray:
        """Value of the level-th derivative at times t: shape (len(t), axes).

        Outside [t0, t_end] the curve is held at its end values (derivatives zero beyond the
        end only if the end was planned at rest, which the docking planner does).
        """
        return self.evaluate_levels(t, (level,))[0]

    def evaluate_levels(self, t: float | np.ndarray, levels: tuple[int, ...] = (0, 1, 2, 3)
                        ) -> tuple[np.ndarray, ...]:
        """`evaluate(t, level)` for each level, sharing the segment lookup and the powers of
        tau: a controller sample asks for all four levels at once, and the same numpy
        operations on the same inputs give the same bits as four separate calls."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        tc = np.clip(tt, self.breaks[0], self.breaks[-1])
        j = np.clip(np.searchsorted(self.breaks, tc, side="right") - 1, 0, len(self.durations) - 1)
        tau = (tc - self.breaks[j]) / self.durations[j]
        one_minus = 1.0 - tau
        top = max(self.hodograph(lv).shape[2] for lv in levels)  # highest degree + 1
        pw = np.array([tau**i for i in range(top)])  # (top, len(t))
        qw = np.array([one_minus**i for i in range(top)])
        outside: np.ndarray | None = None
        outs = []
        for level in levels:
            pts = self.hodograph(level)  # (axes, m, d + 1)
            d = pts.shape[2] - 1
            # comb(d, i) tau^i (1 - tau)^(d - i), row i: elementwise products, exact as before
            basis = self._combs[d] * pw[: d + 1] * qw[d::-1]
            out = np.einsum("atk,kt->ta", pts[:, j, :], basis)
            if level > 0:
                if outside is None:
                    outside = (tt < self.breaks[0]) | (tt > self.breaks[-1])
                out[outside] = 0.0
            outs.append(out)
        return tuple(outs)


class BezierQP:
    """One axis's min-snap QP with a fixed structure; ``solve`` fills in the numbers."""

    def __init__(self, settings: BezierSettings) -> None:
        self.settings = s = settings
        n, m = s.order, s.n_segments
        self.n, self.m = n, m
        self.nv = m * (n + 1)
        self._d = [_diff_matrix(n, lv) for lv in range(4)]
        k = s.cost_derivative
        dk = _diff_matrix(n, k)
        self._q_unit = dk.T @ _bernstein_gram(n - k) @ dk  # per segment, duration 1
        # rows: start (4), end (4), continuity (m-1)*(cont+1), junction waypoints (m-1),
        # velocity m*n, acceleration m*(n-1)
        nc = s.continuity + 1
        self.rows = {
            "start": (0, 4),
            "end": (4, 8),
            "cont": (8, 8 + (m - 1) * nc),
        }
        r = self.rows["cont"][1]
        self.rows["wp"] = (r, r + (m - 1))
        r += m - 1
        self.rows["vel"] = (r, r + m * n)
        r += m * n
        self.rows["acc"] = (r, r + m * (n - 1))
        self.nrows = r + m * (n - 1)
        rr, cc = np.nonzero(self._a_matrix(np.ones(m)))
        self._a_sp = ca.Sparsity.triplet(self.nrows, self.nv, rr.tolist(), cc.tolist())
        self._h_sp = ca.Sparsity.dense(self.nv, self.nv)
        opts: dict = {"error_on_fail": False}
        if s.qp_solver == "qpoases":
            opts.update(printLevel="none")
        elif s.qp_solver == "qrqp":
            opts.update(print_iter=False, print_header=False, print_info=False)
        elif s.qp_solver == "osqp":
            opts.update(osqp={"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9,
                              "polishing": True, "max_iter": 20000})
        elif s.qp_solver == "highs":
            opts.update(highs={"output_flag": False})
        self._qp = ca.conic("bezier_qp", s.qp_solver, {"h": self._h_sp, "a": self._a_sp}, opts)
        self._last_matrices: tuple[bytes, tuple[np.ndarray, ca.DM, ca.DM]] | None = None

    def _a_matrix(self, dur: np.ndarray) -> np.ndarray:
        n, m, s = self.n, self.m, self.settings
        a = np.zeros((self.nrows, self.nv))
        seg = [slice(j * (n + 1), (j + 1) * (n + 1)) for j in range(m)]
        r0 = self.rows["start"][0]
        r1 = self.rows["end"][0]
        for lv in range(4):
            a[r0 + lv, seg[0]] = self._d[lv][0] / dur[0] ** lv
            a[r1 + lv, seg[-1]] = self._d[lv][-1] / dur[-1] ** lv
        r = self.rows["cont"][0]
        for j in range(m - 1):
            for lv in range(s.continuity + 1):
                a[r, seg[j]] = self._d[lv][-1] / dur[j] ** lv
                a[r, seg[j + 1]] = -self._d[lv][0] / dur[j + 1] ** lv
                r += 1
        r = self.rows["wp"][0]
        for j in range(m - 1):
            a[r + j, seg[j + 1].start] = 1.0  # position at the start of segment j + 1
        r = self.rows["vel"][0]
        for j in range(m):
            a[r + j * n : r + (j + 1) * n, seg[j]] = self._d[1] / dur[j]
        r = self.rows["acc"][0]
        for j in range(m):
            a[r + j * (n - 1) : r + (j + 1) * (n - 1), seg[j]] = self._d[2] / dur[j] ** 2
        return a

    def solve(
        self,
        durations: np.ndarray,
        start: np.ndarray,
        end: np.ndarray,
        box: np.ndarray | None = None,
        waypoints: np.ndarray | None = None,
        v_max: float | None = None,
        a_max: float | None = None,
    ) -> tuple[np.ndarray, bool]:
        """Control points (m, n + 1) and success flag.

        ``start`` / ``end``: value, velocity, acceleration, jerk (NaN = free). ``box``: (m, 2)
        lo/hi per segment (None = unbounded). ``waypoints``: (m - 1,) positions at the
        junctions (NaN = free). ``v_max`` / ``a_max`` default to the settings.
        """
        s = self.settings
        dur = np.asarray(durations, dtype=float)
        if dur.shape != (self.m,) or np.any(dur <= 0.0):
            raise ValueError(f"durations must be {self.m} positive values, got {dur}")
        vmax = s.v_max if v_max is None else v_max
        amax = s.a_max if a_max is None else a_max
        a, h_dm, a_dm = self._matrices(dur)
        lba = np.full(self.nrows, -np.inf)
        uba = np.full(self.nrows, np.inf)

        def _eq(rows: tuple[int, int], vals: np.ndarray | None) -> None:
            if vals is None:
                return
            v = np.asarray(vals, dtype=float)
            idx = np.arange(rows[0], rows[0] + len(v))
            ok = np.isfinite(v)
            lba[idx[ok]] = v[ok]
            uba[idx[ok]] = v[ok]

        _eq(self.rows["start"], start)
        _eq(self.rows["end"], end)
        c0, c1 = self.rows["cont"]
        lba[c0:c1] = 0.0
        uba[c0:c1] = 0.0
        _eq(self.rows["wp"], waypoints)
        v0, v1 = self.rows["vel"]
        lba[v0:v1], uba[v0:v1] = -vmax, vmax
        a0, a1 = self.rows["acc"]
        lba[a0:a1], uba[a0:a1] = -amax, amax
        lbx = np.full(self.nv, -np.inf)
        ubx = np.full(self.nv, np.inf)
        if box is not None:
            b = np.asarray(box, dtype=float)
            lbx = np.repeat(b[:, 0], self.n + 1)
            ubx = np.repeat(b[:, 1], self.n + 1)
        sol = self._qp(h=h_dm, g=np.zeros(self.nv), a=a_dm, lba=lba, uba=uba,
                       lbx=lbx, ubx=ubx)
        ok = bool(self._qp.stats().get("success", False))
        c = np.asarray(sol["x"]).ravel().reshape(self.m, self.n + 1)
        if ok:  # double-check: an "optimal" answer must satisfy the constraints
            ax = a @ c.ravel()
            tol = 1e-6 * max(1.0, float(np.max(np.abs(np.nan_to_num(lba, posinf=0, neginf=0)))))
            ok = bool(np.all(ax >= lba - tol) and np.all(ax <= uba + tol)
                      and np.all(c.ravel() >= lbx - tol) and np.all(c.ravel() <= ubx + tol))
        return c, ok

    def _matrices(self, dur: np.ndarray) -> tuple[np.ndarray, ca.DM, ca.DM]:
        """(A, H as a DM, A as a DM) for these durations. A plan solves its four axes with
        the same durations: they are made once for the four (the same numbers each time)."""
        key = dur.tobytes()
        cached = self._last_matrices
        if cached is not None and cached[0] == key:
            return cached[1]
        s = self.settings
        h = np.zeros((self.nv, self.nv))
        for j in range(self.m):
            sl = slice(j * (self.n + 1), (j + 1) * (self.n + 1))
            h[sl, sl] = 2.0 * self._q_unit / dur[j] ** (2 * s.cost_derivative - 1)
        scale = float(np.max(np.abs(h))) or 1.0
        h = h / scale + s.reg * np.eye(self.nv)
        a = self._a_matrix(dur)
        a.flags.writeable = False  # shared by the axes' solves
        made = (a, ca.DM(self._h_sp, h.ravel(order="F")), ca.DM(self._a_sp, a.T[self._mask_t()]))
        self._last_matrices = (key, made)
        return made

    def _mask_t(self) -> np.ndarray:
        """Boolean mask of A's structural nonzeros in column-major order (CasADi's layout)."""
        if not hasattr(self, "_mask_cache"):
            dense = np.zeros((self.nrows, self.nv), dtype=bool)
            rows, cols = self._a_sp.get_triplet()
            dense[rows, cols] = True
            self._mask_cache = dense.T
        return self._mask_cache
