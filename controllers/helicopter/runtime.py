"""The helicopter controller's per-sample logic, transport-free (one ``make_step`` per sample).

Why apart from ``__main__``: the offline tests and the benchmark drive exactly what the
MAVLink process runs. State kept here: the prefilter, the collective's two integrators (the
dynamic extension of Sec. 3.1), the unwrapped heading (ODOMETRY's yaw wraps at +-pi), the
error integrals of integral action and the observer's z.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from controllers.common.compiled import CompiledFunction, compile_function
from controllers.helicopter.enmpc import EnmpcSettings, build_observer, build_step
from controllers.helicopter.model import MEASURED, load_params
from controllers.helicopter.nmpc import OnlineNmpc
from controllers.helicopter.references import Command, Prefilter

__all__ = ["MODES", "HeliController", "compile_step"]

# gcc's flags for the closed form: the ones its numbers were made with (without the RTI's
# -ffp-contract=off; on x86-64 gcc emits the same code either way, checked with objdump)
GCC_FLAGS = ("-O2", "-shared", "-fPIC")


def compile_step(fn: ca.Function) -> CompiledFunction | None:
    """The sample Function as generated C, built now (~1 s of gcc), or None without gcc.
    Outputs are copies: the controller keeps xi and z from one sample to the next."""
    return compile_function(fn, flags=GCC_FLAGS, copy_outputs=True)

NMPC_L2 = (5.0, 5.0, 5.0)
MODES = ("enmpc", "integral", "dobc", "nmpc")  # nmpc: online RTI + the same observer


class HeliController:
    """ENMPC, ENMPC with integral action, or ENMPC + DOBC (observer on from ``dob_on``)."""

    def __init__(self, mode: str, cmd: Command, h: float = 0.01, dob_on: float = 0.0,
                 wn: float = 1.0, zeta: float = 1.0, compiled: bool = True,
                 l2: float | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: expected one of {', '.join(MODES)}")
        self.P = load_params()
        self.settings = EnmpcSettings(h=h, integral=(mode == "integral"))
        if l2 is not None:  # the torque observer's rates (Table 1: 20), for the comparison
            self.settings = replace(self.settings, L2=(l2, l2, l2))
        self.casadi_fn = build_step(self.settings, self.P)
        c_fn = compile_step(self.casadi_fn) if compiled else None
        self.fn = c_fn if c_fn is not None else self.casadi_fn  # generated C when gcc exists
        self.compiled = c_fn is not None
        self.nmpc = OnlineNmpc(self.P) if mode == "nmpc" else None
        # the NMPC's observer: Table 1's L1, but L2 = 5 (with 20 the RTI loop diverges within
        # 1 s in the square under wind: docs/helicopter.md)
        nmpc_l2 = NMPC_L2 if l2 is None else self.settings.L2
        self.obs = (build_observer(replace(self.settings, L2=nmpc_l2), self.P)
                    if mode == "nmpc" else None)
        self.mode, self.cmd, self.h, self.dob_on = mode, cmd, h, dob_on
        self.pre = Prefilter(wn, zeta)
        self.col = self.cold = 0.0
        self.xi = np.zeros(4)
        self.z = np.zeros(6)
        self.observing = False
        self.psi_prev: float | None = None

    def _unwrap(self, psi: float) -> float:
        if self.psi_prev is not None:
            psi += 2.0 * math.pi * round((self.psi_prev - psi) / (2.0 * math.pi))
        self.psi_prev = psi
        return psi

    def _state(self, s: dict[str, float]) -> np.ndarray:
        x = np.array([s[k] for k in MEASURED], dtype=float)
        x[8] = self._unwrap(x[8])
        return np.concatenate((x, [self.col, self.cold]))

    def make_step(self, t: float, signals: dict[str, float]) -> tuple[dict[str, float], dict]:
        """Commands (d_lat, d_lon, d_col, d_ped) and telemetry for the sample at t."""
        X = self._state(signals)
        c, cd = self.cmd(t)
        if self.pre.w is None:  # start the filter at the command: no initial transient
            self.pre.w = c.copy()
        D = self.pre.derivatives(c, cd)
        W = np.concatenate((D[:, 0], D[:, 1], D[:, 2], D[0:3, 3]))
        if self.mode in ("dobc", "nmpc") and not self.observing and t >= self.dob_on - 1e-9:
            self.observing = True  # z so that d-hat = z + l x starts at 0 (no jump)
            self.z = self._z_for_zero(X)
        if self.nmpc is not None:
            return self._nmpc_step(X, D, c, cd)
        t0 = time.perf_counter()
        out = self.fn(X, W, self.xi, self.z, 1.0 if self.observing else 0.0)
        eval_us = 1e6 * (time.perf_counter() - t0)
        u = np.asarray(out[1]).ravel()
        self.xi = np.asarray(out[2]).ravel()
        self.z = np.asarray(out[3]).ravel()
        dhat = np.asarray(out[4]).ravel()
        col_max = self.P["col_max"]
        self.cold += self.h * float(u[2])
        self.col = float(np.clip(self.col + self.h * self.cold, -col_max, col_max))
        if abs(self.col) >= col_max:
            self.cold = 0.0
        cmds = {"d_lat": float(u[0]), "d_lon": float(u[1]), "d_col": self.col,
                "d_ped": float(u[3])}
        # the reference reported is the prefiltered w(t): what the ENMPC is asked to track
        tel = {"ref_x": float(D[0, 0]), "ref_y": float(D[0, 1]), "ref_z": float(D[0, 2]),
               "ref_psi": float(D[0, 3]), "eval_us": eval_us, "dhat_x": float(dhat[0]),
               "dhat_y": float(dhat[1]), "dhat_z": float(dhat[2]),
               "dob_on": 1.0 if self.observing else 0.0}
        self.pre.advance(c, self.h)
        return cmds, tel

    def _nmpc_step(self, X: np.ndarray, D: np.ndarray, c: np.ndarray, cd: np.ndarray
                   ) -> tuple[dict[str, float], dict]:
        """The online NMPC's sample: estimate, one RTI, observer update with the sent u."""
        assert self.nmpc is not None and self.obs is not None  # noqa: S101 - mode invariant
        on = 1.0 if self.observing else 0.0
        dhat = np.asarray(self.obs(X, self.z, np.zeros(4), on)[0]).ravel()
        W = self.nmpc.horizon_reference(D[0], D[1], c, cd, self.pre.wn, self.pre.zeta)  # noqa: N806
        sticks, solve_ms = self.nmpc.solve(X[:12], W, dhat)
        u = sticks - np.array([dhat[3], dhat[4], 0.0, dhat[5]])
        self.z = np.asarray(self.obs(X, self.z, u, on)[1]).ravel()
        self.col = float(u[2])
        self.pre.advance(c, self.h)
        cmds = {"d_lat": float(u[0]), "d_lon": float(u[1]), "d_col": float(u[2]),
                "d_ped": float(u[3])}
        tel = {"ref_x": float(D[0, 0]), "ref_y": float(D[0, 1]), "ref_z": float(D[0, 2]),
               "ref_psi": float(D[0, 3]), "solve_ms": solve_ms, "dhat_x": float(dhat[0]),
               "dhat_y": float(dhat[1]), "dhat_z": float(dhat[2]), "dob_on": on}
        return cmds, tel

    def _z_for_zero(self, X: np.ndarray) -> np.ndarray:
        """The z for which d-hat = 0 at X: one evaluation with on = 1 and z = 0 gives l x."""
        out = self.fn(X, np.zeros(18), self.xi, np.zeros(6), 1.0)
        return -np.asarray(out[4]).ravel()
