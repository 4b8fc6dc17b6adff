"""Depth PID (paper Sec. 2.2-2.3): tau_w from the depth error, T5 = T6 = tau_w / (2 cos zeta).

    e = z_d - z,  tau_w = K_p e + K_i integral(e) + K_d (z_d' - w)

(the derivative from the measured heave velocity, z' = w, so no differentiation of a noisy
signal). The integral is frozen while the output saturates (anti-windup). The gains come from
the WOA tuning command (``python -m controllers.rov.woa``) through a TOML file.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEFAULT_GAINS_PATH = Path(__file__).with_name("depth_pid_gains.toml")


@dataclass(frozen=True)
class DepthPidSettings:
    """Gains (N/m, N/(m s), N s/m) and the sample time."""

    Kp: float = 1000.0
    Ki: float = 50.0
    Kd: float = 1000.0
    dt: float = 0.01

    def __post_init__(self) -> None:
        problems = [f"{n} must be >= 0, got {getattr(self, n)!r}" for n in ("Kp", "Ki", "Kd")
                    if not getattr(self, n) >= 0.0]
        if not self.dt > 0.0:
            problems.append(f"dt must be > 0, got {self.dt!r}")
        if problems:
            raise ValueError("invalid DepthPidSettings: " + "; ".join(problems))

    @classmethod
    def from_file(cls, path: Path | None = None, dt: float = 0.01) -> DepthPidSettings:
        """Gains from the tuning command's TOML (``[gains] Kp, Ki, Kd``)."""
        path = DEFAULT_GAINS_PATH if path is None else Path(path)
        with path.open("rb") as fh:
            g = tomllib.load(fh)["gains"]
        return cls(Kp=float(g["Kp"]), Ki=float(g["Ki"]), Kd=float(g["Kd"]), dt=dt)



class DepthPid:
    """``make_step(z, w, z_d, dz_d)`` -> (T5, T6) set-points, clipped at thrust_max."""

    def __init__(self, settings: DepthPidSettings, params: dict[str, float]) -> None:
        self.settings = settings
        self._k_alloc = 1.0 / (2.0 * math.cos(params["zeta"]))
        self._umax = params["thrust_max"]
        self.reset()

    def reset(self) -> None:
        self._integral = 0.0

    def make_step(self, z: float, w: float, z_d: float, dz_d: float) -> np.ndarray:
        s = self.settings
        e = z_d - z
        tau_w = s.Kp * e + s.Ki * (self._integral + e * s.dt) + s.Kd * (dz_d - w)
        u = tau_w * self._k_alloc
        if abs(u) < self._umax:  # anti-windup: integrate only while unsaturated
            self._integral += e * s.dt
        u = min(max(u, -self._umax), self._umax)
        return np.array([u, u])
