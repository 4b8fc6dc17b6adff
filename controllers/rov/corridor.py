"""Docking corridor of the ROV paper (Sec. 3.3): free box meet camera view.

Paper: "Optimization of Trajectory Generation and Tracking Control Method for Autonomous
Underwater Docking" (J. Mar. Sci. Eng., 2024).

The docking station is at the NED origin and the ROV approaches along the x axis. For a point
at distance |x| from the station, the lights (spaced L_h across, L_v up-down) stay inside a
camera view of horizontal angle alpha and vertical angle beta while

    |y| <= H_y(x) = tan(alpha / 2) |x| - L_h / 2,    |z| <= H_z(x) = tan(beta / 2) |x| - L_v / 2

(Eq. (22) read as half-widths of the admissible offset around the station axis). The corridor
of segment j is the box Omega_j = W ∩ G_j: W an axis-aligned obstacle-free box (the paper
grows W from an ESDF; with no obstacle map here it is given directly), G_j the view box over
the x-range of the segment, sized at the end nearest the station so that the whole box lies in
the view cone. Close to the station the cone shrinks below the docking tolerance; the
half-widths are then floored at ``min_half_width`` (the last metres are flown on the final
approach, where the paper's boxes also stop shrinking). The heading gets a box too (paper:
mu in {x, y, z, psi}): the span of the start and end headings plus ``psi_margin``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CorridorSettings:
    """Geometry of the corridor; frozen so a planner built on it cannot drift.

    alpha = beta = 80 deg are the paper's (Sec. 5.1). The light spacings L_h, L_v and the free
    box are not given in the paper: 0.4 m x 0.3 m lights on the station's entrance and a
    free box 14 m x 12 m x 6 m in front of the station (x <= 0.5 m: the station itself is the
    obstacle behind the docking point).
    """

    alpha_deg: float = 80.0
    beta_deg: float = 80.0
    light_spacing_h: float = 0.4
    light_spacing_v: float = 0.3
    free_box: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
        (-14.0, 0.5),
        (-6.0, 6.0),
        (-3.0, 3.0),
    )
    min_half_width: float = 0.3
    psi_margin: float = 0.3

    def __post_init__(self) -> None:
        problems = []
        for name in ("alpha_deg", "beta_deg"):
            v = getattr(self, name)
            if not 0.0 < v < 180.0:
                problems.append(f"{name} must be in (0, 180) deg, got {v!r}")
        for name in ("light_spacing_h", "light_spacing_v", "psi_margin"):
            if not getattr(self, name) >= 0.0:
                problems.append(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.min_half_width > 0.0:
            problems.append(f"min_half_width must be > 0, got {self.min_half_width!r}")
        if len(self.free_box) != 3 or any(len(b) != 2 or not b[0] < b[1] for b in self.free_box):
            problems.append(f"free_box must be three (lo, hi) pairs with lo < hi, got "
                            f"{self.free_box!r}")
        if problems:
            raise ValueError("invalid CorridorSettings: " + "; ".join(problems))



class DockingCorridor:
    """Builds the per-segment boxes Omega_j (rows x, y, z, psi; columns lo, hi)."""

    def __init__(self, settings: CorridorSettings | None = None) -> None:
        self.settings = settings or CorridorSettings()

    def view_half_widths(self, x: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(H_y, H_z) of Eq. (22) at distance |x|, floored at ``min_half_width``."""
        s = self.settings
        d = np.abs(np.asarray(x, dtype=float))
        hy = np.tan(math.radians(s.alpha_deg) / 2.0) * d - s.light_spacing_h / 2.0
        hz = np.tan(math.radians(s.beta_deg) / 2.0) * d - s.light_spacing_v / 2.0
        return np.maximum(hy, s.min_half_width), np.maximum(hz, s.min_half_width)

    def contains(self, p: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether the position p = [x, y, z] is inside the free box and the view cone."""
        p = np.asarray(p, dtype=float)
        fb = np.array(self.settings.free_box)
        if np.any(p < fb[:, 0] - tol) or np.any(p > fb[:, 1] + tol):
            return False
        hy, hz = self.view_half_widths(p[0])
        return bool(abs(p[1]) <= hy + tol and abs(p[2]) <= hz + tol)

    def boxes(self, x_ranges: np.ndarray, psi_span: tuple[float, float]) -> np.ndarray:
        """Boxes for segments whose x-coordinate spans x_ranges[j] = (lo, hi).

        Returns an array (m, 4, 2): per segment the [lo, hi] of x, y, z, psi. The view box is
        sized at the end of the x-range nearest the station, so Omega_j lies in the cone for
        every x of the segment.
        """
        s = self.settings
        xr = np.asarray(x_ranges, dtype=float).reshape(-1, 2)
        fb = np.array(s.free_box)
        out = np.zeros((len(xr), 4, 2))
        plo, phi = min(psi_span) - s.psi_margin, max(psi_span) + s.psi_margin
        for j, (a, b) in enumerate(xr):
            lo, hi = max(min(a, b), fb[0, 0]), min(max(a, b), fb[0, 1])
            near = 0.0 if lo <= 0.0 <= hi else min(abs(lo), abs(hi))
            hy, hz = self.view_half_widths(near)
            out[j, 0] = (lo, hi)
            out[j, 1] = (max(-hy, fb[1, 0]), min(hy, fb[1, 1]))
            out[j, 2] = (max(-hz, fb[2, 0]), min(hz, fb[2, 1]))
            out[j, 3] = (plo, phi)
        return out
