"""Commands of paper 002's cases and the second-order prefilter of Eq. 72 (Fig. 4).

Why a prefilter: the ENMPC needs the reference and its derivatives up to the relative
degree; G(s) = wn^2 / (s^2 + 2 zeta wn s + wn^2) smooths a step command and gives w, w', w''
from its states, and w''', w'''' from its own equation with the command's rate (zero for
steps, the speed for a ramp), so no numerical differentiation is done.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["CASES", "Command", "Prefilter", "command"]

Command = Callable[[float], tuple[np.ndarray, np.ndarray]]  # t -> (c[4], c'[4]): x y z psi


def square(side: float = 2.0, leg: float = 10.0, alt: float = 1.0, t0: float = 5.0) -> Command:
    """Fig. 5: a square of ``side`` m centred on the origin, a corner every ``leg`` s from t0,
    starting at (-side/2, -side/2), ``alt`` m up; heading held at 0."""
    h = side / 2.0
    corners = [(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)]

    def c(t: float) -> tuple[np.ndarray, np.ndarray]:
        k = 0 if t < t0 else min(int((t - t0) // leg) + 1, len(corners) - 1)
        x, y = corners[k]
        return np.array([x, y, -alt, 0.0]), np.zeros(4)
    return c


def hover(alt: float = 0.5) -> Command:
    """Figs. 7-10: hover at the origin, ``alt`` m up, heading 0."""
    def c(t: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.0, 0.0, -alt, 0.0]), np.zeros(4)
    return c


def pirouette(speed: float = 0.3, rate_deg: float = 120.0, t0: float = 3.0, dist: float = 2.4,
              alt: float = 1.0) -> Command:
    """Fig. 11: from hover at (-dist/2, 0), a straight line along x at ``speed`` m/s while
    yawing at ``rate_deg`` deg/s, from t0 until ``dist`` m are flown; then hover."""
    rate = math.radians(rate_deg)
    t1 = t0 + dist / speed

    def c(t: float) -> tuple[np.ndarray, np.ndarray]:
        tt = min(max(t - t0, 0.0), t1 - t0)
        moving = t0 <= t < t1
        pos = np.array([-dist / 2.0 + speed * tt, 0.0, -alt, rate * tt])
        return pos, np.array([speed, 0.0, 0.0, rate]) if moving else np.zeros(4)
    return c


CASES: dict[str, Callable[..., Command]] = {"square": square, "hover": hover,
                                            "pirouette": pirouette}


def command(text: str) -> Command:
    """``square`` or ``pirouette:speed=0.3,rate_deg=120`` -> a command function."""
    name, _, rest = text.partition(":")
    if name not in CASES:
        raise ValueError(f"unknown helicopter case {name!r}; known: {', '.join(sorted(CASES))}")
    kw = {k: float(v) for k, _, v in (i.partition("=") for i in filter(None, rest.split(",")))}
    return CASES[name](**kw)


@dataclass
class Prefilter:
    """Eq. 72 per channel, integrated exactly enough (RK4 at the sample period)."""

    wn: float = 1.0  # rad/s
    zeta: float = 1.0

    def __post_init__(self) -> None:
        if not (self.wn > 0.0 and self.zeta > 0.0):
            raise ValueError("prefilter needs wn > 0 and zeta > 0")
        self.w: np.ndarray | None = None
        self.wd = np.zeros(4)

    def _acc(self, w: np.ndarray, wd: np.ndarray, c: np.ndarray) -> np.ndarray:
        return self.wn ** 2 * (c - w) - 2.0 * self.zeta * self.wn * wd

    def derivatives(self, c: np.ndarray, cd: np.ndarray) -> np.ndarray:
        """Rows w, w', w'', w''', w'''' (5 x 4) at the current filter state."""
        if self.w is None:
            self.w = c.copy()
        a2 = self._acc(self.w, self.wd, c)
        a3 = self.wn ** 2 * (cd - self.wd) - 2.0 * self.zeta * self.wn * a2
        a4 = self.wn ** 2 * (-a2) - 2.0 * self.zeta * self.wn * a3
        return np.vstack((self.w, self.wd, a2, a3, a4))

    def advance(self, c: np.ndarray, h: float) -> None:
        """One step of h with the command held (RK4)."""
        if self.w is None:
            self.w = c.copy()

        def f(w: np.ndarray, wd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return wd, self._acc(w, wd, c)
        k1 = f(self.w, self.wd)
        k2 = f(self.w + 0.5 * h * k1[0], self.wd + 0.5 * h * k1[1])
        k3 = f(self.w + 0.5 * h * k2[0], self.wd + 0.5 * h * k2[1])
        k4 = f(self.w + h * k3[0], self.wd + h * k3[1])
        self.w = self.w + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        self.wd = self.wd + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
