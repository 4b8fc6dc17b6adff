"""Reference trajectories of the hovercraft paper (Sec. 4.2), generic in time.

Paper: "Trajectory Tracking of Unmanned Hovercraft: Event-Triggered NMPC Under Actuation
Limits and Disturbances" (Actuators, 2026).

Each reference gives ``[x_d, y_d, psi_d]`` for an array of times. The heading is the direction
of the analytic velocity, ``psi_d = atan2(y_d', x_d')``, made *continuous in time*: an NMPC
evaluates the reference at arbitrary times t .. t + Np h, so every call must land on the same
branch. The rule (well defined for any set of times, in any order): psi_d(0) is the principal
value of atan2 at t = 0, and psi_d is continuous in t. It is implemented by an unwrapped table
on a fine integer-indexed grid that only chooses the 2 pi branch; the value itself is the exact
analytic atan2, so the table's resolution does not affect accuracy.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = [
    "REFERENCES", "TWO_PI", "Lemniscate", "Sinusoid", "TrajectoryReference", "parse_reference",
    "reference",
]

TWO_PI = 2.0 * math.pi


class TrajectoryReference:
    """Base class: subclasses give position and analytic velocity; this adds the heading."""

    name: str = ""

    def __init__(self, table_dt: float = 0.01) -> None:
        if not table_dt > 0.0:
            raise ValueError(f"table_dt must be > 0, got {table_dt}")
        self._dt = float(table_dt)
        self._i_lo = 0
        self._i_hi = -1
        self._table = np.zeros(0)
        self._grid = np.zeros(0)  # the table's own indices (np.interp's xp), kept with it

    # --- to be provided by subclasses ---------------------------------------------------
    def position(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_d, y_d) at times t."""
        raise NotImplementedError

    def velocity(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_d', y_d') at times t (analytic)."""
        raise NotImplementedError

    # --- heading --------------------------------------------------------------------------
    def position_velocity(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """(x_d, y_d, x_d', y_d') at times t: `at` needs both; a subclass whose position and
        velocity share terms may compute them once (the same numbers)."""
        return (*self.position(t), *self.velocity(t))

    def _principal_heading(self, t: np.ndarray) -> np.ndarray:
        dx, dy = self.velocity(t)
        return np.arctan2(dy, dx)

    def _ensure_table(self, t_min: float, t_max: float) -> None:
        """Grow the branch table (doubling) so it covers [t_min, t_max] and t = 0."""
        i_lo = min(0, math.floor(t_min / self._dt) - 1)
        i_hi = max(0, math.ceil(t_max / self._dt) + 1)
        if self._table.size and i_lo >= self._i_lo and i_hi <= self._i_hi:
            return
        if self._table.size == 0:
            self._i_lo, self._i_hi = 0, 0
        span = max(self._i_hi - self._i_lo, 1000)  # grow by doubling: amortised O(1)
        if i_lo < self._i_lo:
            i_lo = min(i_lo, self._i_lo - span)
        else:
            i_lo = self._i_lo
        if i_hi > self._i_hi:
            i_hi = max(i_hi, self._i_hi + span)
        else:
            i_hi = self._i_hi
        grid = self._dt * np.arange(i_lo, i_hi + 1)
        unwrapped = np.unwrap(self._principal_heading(grid))
        i0 = -i_lo  # index of t = 0
        p0 = self._principal_heading(np.zeros(1))[0]
        unwrapped -= TWO_PI * round((unwrapped[i0] - p0) / TWO_PI)
        self._i_lo, self._i_hi, self._table = i_lo, i_hi, unwrapped
        self._grid = np.arange(unwrapped.size)

    def heading(self, t: np.ndarray) -> np.ndarray:
        """Continuous psi_d(t) by the module's unwrap rule (anchored at the t = 0 value)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.size == 0:
            return np.zeros(0)
        return self._on_branch(t, self._principal_heading(t))

    def _on_branch(self, t: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """The principal headings `psi` at times t moved to the table's branch."""
        self._ensure_table(float(t.min()), float(t.max()))
        grid_t = (t / self._dt) - self._i_lo
        approx = np.interp(grid_t, self._grid, self._table)
        return psi + TWO_PI * np.round((approx - psi) / TWO_PI)

    def heading_near(self, t: float, psi_prev: float) -> float:
        """psi_d(t) on the 2 pi branch nearest ``psi_prev`` (for step-by-step callers)."""
        psi = float(self._principal_heading(np.array([float(t)]))[0])
        return psi + TWO_PI * round((psi_prev - psi) / TWO_PI)

    def at(self, t: np.ndarray) -> np.ndarray:
        """Reference rows ``[x_d, y_d, psi_d]`` for each time, shape (len(t), 3)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        rows = np.empty((t.size, 3))
        if t.size == 0:
            return rows
        xd, yd, dx, dy = self.position_velocity(t)
        rows[:, 0], rows[:, 1] = xd, yd
        rows[:, 2] = self._on_branch(t, np.arctan2(dy, dx))
        return rows


class Lemniscate(TrajectoryReference):
    """Case 1: x_d = A sin(wt)/(1+cos^2 wt), y_d = A sin(wt)cos(wt)/(1+cos^2 wt).

    The paper gives neither A nor w. Defaults A = 3 m, w = 0.2 rad/s: a 6 m x 2.1 m
    figure-eight with a 31 s period; speed A w / sqrt(2) = 0.42 m/s at the origin crossing
    and A w = 0.6 m/s at the lobe tips. Holding 0.6 m/s against the nominal surge damping
    costs about 0.66 N of the 1.5 N thrust limit, leaving margin to turn at the lobe tips
    with |tau_r| <= 2 N.m. It starts at the origin heading along the +x,+y diagonal
    (psi_d(0) = pi/4).
    """

    name = "case1"

    def __init__(self, A: float = 3.0, w: float = 0.2, table_dt: float = 0.01) -> None:  # noqa: N803
        super().__init__(table_dt)
        if not A > 0.0 or not w > 0.0:
            raise ValueError(f"lemniscate needs A > 0 and w > 0, got A={A}, w={w}")
        self.A, self.w = float(A), float(w)

    def position(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, c = np.sin(self.w * t), np.cos(self.w * t)
        d = 1.0 + c * c
        return self.A * s / d, self.A * s * c / d

    def velocity(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, c = np.sin(self.w * t), np.cos(self.w * t)
        return self._velocity(s, c, 1.0 + c * c)

    def _velocity(self, s: np.ndarray, c: np.ndarray,
                  d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = self.A * self.w / (d * d)
        dx = k * c * (3.0 - c * c)
        dy = k * ((c * c - s * s) * d + 2.0 * s * s * c * c)
        return dx, dy

    def position_velocity(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        """One sin and cos of w t for both (the same expressions as position, velocity)."""
        s, c = np.sin(self.w * t), np.cos(self.w * t)
        d = 1.0 + c * c
        return (self.A * s / d, self.A * s * c / d, *self._velocity(s, c, d))


class Sinusoid(TrajectoryReference):
    """Case 2: x_d = a t, y_d = a sin(t) (the paper's frequency 1 rad/s is kept).

    The paper gives no a. Default a = 0.3 m/s: peak speed a sqrt(2) = 0.42 m/s (the
    lemniscate's origin-crossing speed) needs about 0.4 N of the 1.5 N surge limit, and the
    heading psi_d = atan(cos t) swings +-45 deg at up to 0.5 rad/s, well inside the yaw
    authority. Why not 0.5: with the paper's weights (R = 1 on the absolute thrust, a 0.8 s
    horizon) the NMPC trails the reference by roughly the thrust it saves, and in the offline
    loop a = 0.5 gave a 0.6 m lag (x MSE 0.35), a = 0.3 about 0.28 m (x MSE 0.08). x_d' = a > 0,
    so the heading never wraps.
    """

    name = "case2"

    def __init__(self, a: float = 0.3, table_dt: float = 0.01) -> None:
        super().__init__(table_dt)
        if not a > 0.0:
            raise ValueError(f"sinusoid needs a > 0, got a={a}")
        self.a = float(a)

    def position(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.a * t, self.a * np.sin(t)

    def velocity(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.full_like(t, self.a), self.a * np.cos(t)


REFERENCES: dict[str, Callable[..., TrajectoryReference]] = {
    "case1": Lemniscate,
    "case2": Sinusoid,
}


def reference(name: str, **params: float) -> TrajectoryReference:
    """Build a reference by name ("case1", "case2") with optional shape parameters."""
    try:
        factory = REFERENCES[name]
    except KeyError:
        known = ", ".join(sorted(REFERENCES))
        raise ValueError(f"unknown reference {name!r}; known: {known}") from None
    return factory(**params)


def parse_reference(text: str) -> TrajectoryReference:
    """`case1` or `case1:A=3,w=0.2` -> a reference object (the controllers' --reference)."""
    name, _, rest = text.partition(":")
    params = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        params[key] = float(value)
    return reference(name, **params)
