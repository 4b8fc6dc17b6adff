"""The paper's reference trajectories (paper 001 Sec. 6), positions in its z-up frame.

Every circle starts at the origin, where the vehicle hovers at t = 0, and its phase speed
ramps up as 1 - exp(-t / T_ramp), so the reference starts at rest instead of at 1 m/s
(the paper's runs start from a hover, too). Sizes and speeds are the paper's where it gives
them; where it does not, the choice is stated beside the trajectory.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

T_RAMP = 1.0  # s, phase-speed ramp of the circles


def _phase(t: np.ndarray, omega: float) -> np.ndarray:
    t = np.maximum(np.asarray(t, float), 0.0)
    return omega * (t - T_RAMP * (1.0 - np.exp(-t / T_RAMP)))


def _circle(t: np.ndarray, radius: float, speed: float) -> tuple[np.ndarray, np.ndarray]:
    a = _phase(t, speed / radius)
    return radius * np.sin(a), radius * (1.0 - np.cos(a))


def _smooth_step(t: np.ndarray, t0: float, dur: float) -> np.ndarray:
    s = np.clip((np.asarray(t, float) - t0) / dur, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(math.pi * s)


def payload_drop(t: np.ndarray) -> np.ndarray:
    """Circle of radius 1.5 m at 1 m/s and 1.5 m height (paper 001 Sec. 6.1)."""
    x, y = _circle(t, 1.5, 1.0)
    return np.column_stack((x, y, np.full_like(x, 1.5)))


def delivery(t: np.ndarray) -> np.ndarray:
    """Paper 004 Sec. 3.2: circle of radius 1 m at 1.5 m; speed not given: 1 m/s."""
    x, y = _circle(t, 1.0, 1.0)
    return np.column_stack((x, y, np.full_like(x, 1.5)))


GE_HIGH, GE_LOW = 0.7, 0.15  # m, paper 001 Sec. 6.2


def ground_effect(t: np.ndarray) -> np.ndarray:
    """Circle of radius 1 m (0.5 m/s: not given), z = 0.7 m, down to 0.15 m for the half
    circles of sections II and IV and back (paper 001 Fig. 13), 2 s transitions."""
    x, y = _circle(t, 1.0, 0.5)
    low = (_smooth_step(t, 4.0, 2.0) - _smooth_step(t, 12.0, 2.0)
           + _smooth_step(t, 20.0, 2.0) - _smooth_step(t, 28.0, 2.0))
    return np.column_stack((x, y, GE_HIGH - (GE_HIGH - GE_LOW) * low))


def slanted_circle(t: np.ndarray) -> np.ndarray:
    """Case 3a: circle of radius 1 m (0.5 m/s: not given) tilted so z = 1 + 0.3 y."""
    x, y = _circle(t, 1.0, 0.5)
    return np.column_stack((x, y, 1.0 + 0.3 * y))


def hover_sine(t: np.ndarray) -> np.ndarray:
    """Case 3b: hover at the origin, z = 1 + 0.25 sin(2 pi t / 8) (amplitude and period not
    given)."""
    t = np.asarray(t, float)
    z = 1.0 + 0.25 * np.sin(2.0 * math.pi * t / 8.0) * _smooth_step(t, 0.0, 2.0)
    return np.column_stack((np.zeros_like(t), np.zeros_like(t), z))


REFERENCES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "payload_drop": payload_drop, "delivery": delivery, "ground_effect": ground_effect,
    "slanted_circle": slanted_circle, "hover_sine": hover_sine,
}


def reference(name: str) -> Callable[[np.ndarray], np.ndarray]:
    """The named reference; a ValueError lists the names."""
    if name not in REFERENCES:
        raise ValueError(f"unknown reference {name!r}: expected one of {sorted(REFERENCES)}")
    return REFERENCES[name]
