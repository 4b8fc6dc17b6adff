"""The field path: straights and 15 m arcs, and the NMPC's nearest-point reference."""

from __future__ import annotations

import math

import numpy as np

SPACING = 0.05  # m between path points


def field_path() -> np.ndarray:
    """(n, 3) points [x, y, heading]: 20 m north, a right quarter circle of 15 m, 25 m east,
    another right quarter circle, 20 m south (paper 004: straight and curved segments)."""
    pts: list[tuple[float, float, float]] = []

    def straight(x0, y0, psi, length):
        for s in np.arange(0.0, length, SPACING):
            pts.append((x0 + s * math.cos(psi), y0 + s * math.sin(psi), psi))
        return x0 + length * math.cos(psi), y0 + length * math.sin(psi)

    def arc(x0, y0, psi0, radius):  # right turn of 90 deg (heading grows, NED)
        cx, cy = x0 - radius * math.sin(psi0), y0 + radius * math.cos(psi0)
        for s in np.arange(0.0, radius * math.pi / 2, SPACING):
            psi = psi0 + s / radius
            pts.append((cx + radius * math.sin(psi), cy - radius * math.cos(psi), psi))
        psi = psi0 + math.pi / 2
        return cx + radius * math.sin(psi), cy - radius * math.cos(psi)

    x, y = straight(0.0, 0.0, 0.0, 20.0)
    x, y = arc(x, y, 0.0, 15.0)
    x, y = straight(x, y, math.pi / 2, 25.0)
    x, y = arc(x, y, math.pi / 2, 15.0)
    straight(x, y, math.pi, 20.0)
    return np.array(pts)


class NearestPointReference:
    """The paper's reference: the path point nearest the robot, then the next N points at
    the distance the robot covers per sample; psi_ref = heading + lambda pi, the branch
    nearest the robot's psi."""

    def __init__(self, path: np.ndarray, window: int = 400) -> None:
        self.path = path
        self.window = window
        self._i = 0

    def nearest(self, x: float, y: float) -> int:
        lo, hi = self._i, min(len(self.path), self._i + self.window)
        d = np.hypot(self.path[lo:hi, 0] - x, self.path[lo:hi, 1] - y)
        self._i = lo + int(np.argmin(d))
        return self._i

    def horizon(self, x: float, y: float, psi: float, step_m: float, n: int) -> np.ndarray:
        """(n + 1, 3) references from the nearest point on."""
        i0 = self.nearest(x, y)
        stride = max(1, int(round(step_m / SPACING)))
        idx = np.minimum(i0 + stride * np.arange(n + 1), len(self.path) - 1)
        ref = self.path[idx].copy()
        ref[:, 2] += 2 * math.pi * np.round((psi - ref[:, 2]) / (2 * math.pi))
        return ref
