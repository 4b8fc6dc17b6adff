"""Backstepping tracking law (paper Eq. (34) and the BSC baseline of Sec. 5.2).

With eta~ = eta - eta_d, eta_r' = eta_d' - eta~, s = eta' - eta_r' and v_r = J^T(psi) eta_r':

    tau = M v_r' + C(v) v_r + D(v) v_r - J^T K_p eta~ - J^T K_d s

(g(eta) = 0). It serves twice: as the BSC baseline (4 DOF, K_p = K_d = 1e3 I, thrusts from
the pseudo-inverse allocation, clipped at the 500 N limit) and as the NMPC's auxiliary law
l(xi) (horizontal 3 DOF, G_p = G_d = I) in the Lyapunov contraction constraint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.rov.model import allocation_pinv, coriolis, damping, mass_diag

DOF_SETS = ("4dof", "horizontal")


def backstepping_tau(
    p: dict[str, float],
    x: np.ndarray,
    ref: tuple[np.ndarray, np.ndarray, np.ndarray],
    kp: np.ndarray,
    kd: np.ndarray,
) -> np.ndarray:
    """tau (4: surge, sway, heave, yaw) of the law above at 8-state x.

    ``ref`` = (eta_d, eta_d', eta_d''), each (4,) over x, y, z, psi; ``kp``, ``kd`` diagonals (4,).
    """
    eta, nu = x[:4], x[4:]
    eta_d, deta_d, ddeta_d = (np.asarray(a, dtype=float).ravel() for a in ref)
    psi, r = eta[3], nu[3]
    c, s = math.cos(psi), math.sin(psi)
    jt = np.array([[c, s, 0, 0], [-s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])  # J^T
    djt = r * np.array([[-s, c, 0, 0], [-c, -s, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0.0]])
    deta = jt.T @ nu
    e = eta - eta_d
    deta_r = deta_d - e
    ddeta_r = ddeta_d - (deta - deta_d)
    sv = deta - deta_r
    nu_r = jt @ deta_r
    dnu_r = jt @ ddeta_r + djt @ deta_r
    m = mass_diag(p)
    return (m * dnu_r + (coriolis(p, nu) + damping(p, nu)) @ nu_r
            - jt @ (np.asarray(kp) * e) - jt @ (np.asarray(kd) * sv))


@dataclass(frozen=True)
class BscSettings:
    """Paper Sec. 5.2: K_p = K_d = diag(1e3, 1e3, 1e3, 1e3) (x, y, z, psi).

    ``dofs = "4dof"`` is the paper's baseline (it controls depth too); ``"horizontal"`` leaves
    T5/T6 at zero for a separate depth loop.
    """

    Kp: tuple[float, float, float, float] = (1e3, 1e3, 1e3, 1e3)
    Kd: tuple[float, float, float, float] = (1e3, 1e3, 1e3, 1e3)
    dofs: str = "4dof"
    saturate: bool = True

    def __post_init__(self) -> None:
        problems = []
        for name in ("Kp", "Kd"):
            v = getattr(self, name)
            if len(v) != 4 or any(not (g > 0.0) for g in v):
                problems.append(f"{name} must be 4 positive gains, got {v!r}")
        if self.dofs not in DOF_SETS:
            problems.append(f"dofs must be one of {DOF_SETS}, got {self.dofs!r}")
        if problems:
            raise ValueError("invalid BscSettings: " + "; ".join(problems))



class BacksteppingController:
    """BSC baseline: ``make_step(t, x)`` -> six thrust commands and info."""

    def __init__(self, settings: BscSettings, params: dict[str, float], trajectory) -> None:
        self.settings = settings
        self.params = params
        self.trajectory = trajectory
        self._pinv = allocation_pinv(params)
        self._umax = params["thrust_max"]

    def make_step(self, t: float, x: np.ndarray) -> tuple[np.ndarray, dict]:
        x = np.asarray(x, dtype=float)
        if x.shape[0] < 8:
            raise ValueError(f"state must have at least 8 entries, got {x.shape}")
        pos, vel, acc, _ = self.trajectory.sample(t)
        tau = backstepping_tau(self.params, x[:8], (pos[0], vel[0], acc[0]),
                               np.array(self.settings.Kp), np.array(self.settings.Kd))
        u = self._pinv @ tau
        if self.settings.dofs == "horizontal":
            u[4:] = 0.0
        if self.settings.saturate:
            u = np.clip(u, -self._umax, self._umax)
        return u, {"tau": tau, "solve_ms": 0.0, "status": "success"}
