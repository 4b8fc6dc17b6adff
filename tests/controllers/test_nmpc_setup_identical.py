"""The NMPC's set-up around the solve (clips, warm start, cost) gives main's numbers bit for
bit: `make_step` against the code it replaced (kept here verbatim: numpy clips, the warm
start's index gathers, the cost's numpy expression), both controllers fed the same seeded
states over several hundred samples, with shifts of several intervals, input overrides,
cold restarts, limits that bind and the terminal box.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from controllers.common.references import parse_reference
from controllers.hovercraft.model import NX, load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings, wrap_angle


def _main_guess(nmpc: HovercraftNMPC, z0: np.ndarray, shift: int) -> np.ndarray:
    """main's `WarmStart.guess`: index gathers, a fresh array per prediction."""
    warm, old = nmpc._warm, nmpc._w
    n, iz = warm._n, warm._iz
    w = np.empty(warm._nw)
    if old is None:
        w[iz] = z0
        w[warm._idu] = 0.0
    else:
        s = min(max(shift, 1), n)
        dst, src, zeroed = warm._plan(s)
        w[dst] = old[src]
        w[zeroed] = 0.0
        for k in range(n + 1 - s, n + 1):
            w[iz[k]] = warm.predict(w[iz[k - 1]])
    w[iz[0]] = z0
    return w


class MainNmpc(HovercraftNMPC):
    """`make_step` as main has it (numpy clips and cost, the index-gather warm start)."""

    def make_step(self, t: float, x: np.ndarray, u_prev: np.ndarray | None = None,
                  shift: int = 1) -> tuple[np.ndarray, dict]:
        x = np.asarray(x, dtype=float).copy()
        if self._psi_prev is not None:
            x[2] = self._psi_prev + wrap_angle(x[2] - self._psi_prev)
        self._psi_prev = float(x[2])
        if u_prev is not None:
            self._u_prev = np.asarray(u_prev, dtype=float).copy()
        u_max, du_max = self._u_max, self._du_max
        u_last = np.minimum(np.maximum(self._u_prev, self._neg_u_max), u_max)
        z0 = np.concatenate((x, u_last))
        yref = self._yref(t, float(x[2]))
        w0 = _main_guess(self, z0, shift)
        if self.settings.terminal_eps is None:
            lbw, ubw = self._lbw_k, self._ubw_k
        else:
            lbw, ubw = self._lbw.copy(), self._ubw.copy()
        lbw[self._z0_at] = z0
        ubw[self._z0_at] = z0
        if self.settings.terminal_eps is not None:
            self._terminal_box(lbw, ubw, yref[-1])
        g = self._gmap @ yref.ravel()
        t0 = time.perf_counter()
        w, status, iters = self._solve_rti(w0, g, lbw, ubw)
        solve_ms = 1e3 * (time.perf_counter() - t0)
        self._w = w
        du0 = np.minimum(np.maximum(w[self._du0_at], self._neg_du_max), du_max)
        u = np.minimum(np.maximum(u_last + du0, self._neg_u_max), u_max)
        self._u_prev = u.copy()
        cost = float(
            0.5 * np.dot(self._hdiag, w * w) + np.dot(g, w) + np.sum(self._wy * yref * yref)
        )
        return u, {"solve_ms": solve_ms, "status": status, "iters": iters, "cost": cost}


def _bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype=float).tobytes()


@pytest.mark.parametrize("settings", [
    NmpcSettings(),
    NmpcSettings(du_max=(0.05, 0.05), u_max=(0.3, 0.2)),  # the clips bind most samples
    NmpcSettings(Np=5, terminal_eps=3.0),
], ids=["default", "clipped", "terminal"])
def test_make_step_matches_mains_code_bit_for_bit(settings: NmpcSettings) -> None:
    params, ref = load_params(), parse_reference("case1")
    new, old = HovercraftNMPC(settings, params, ref), MainNmpc(settings, params, ref)
    rng = np.random.default_rng(15)
    x = np.array([0.0, 0.0, 0.78, 0.3, 0.0, 0.0])
    t_us, clipped, shifted = 0, 0, 0
    for k in range(400):
        if new.prediction is not None:  # the plant as predicted, measured with noise
            x = new.prediction[1]
        x = x + rng.normal(0.0, 0.01, NX)
        if k % 37 == 5:  # a heading measured wrapped by a turn
            x[2] += 2 * math.pi
        shift = 1 + int(rng.integers(0, 3)) if k % 11 == 3 else 1
        shifted += shift > 1
        t_us += 100_000 * shift
        u_prev = rng.normal(0.0, 1.0, 2) if k % 17 == 9 else None  # beyond the limits too
        if k == 200:  # a cold start partway
            new.reset()
            old.reset()
        z0 = np.concatenate((x, rng.normal(0.0, 0.1, 2)))
        assert _bits(new._warm.guess(new._w, z0, shift)) == _bits(_main_guess(old, z0, shift))
        args = (t_us * 1e-6, x.copy(), None if u_prev is None else u_prev.copy(), shift)
        u_new, info_new = new.make_step(*args)
        u_old, info_old = old.make_step(*args)
        assert _bits(u_new) == _bits(u_old), k
        assert _bits(np.array(info_new["cost"])) == _bits(np.array(info_old["cost"])), k
        assert (info_new["iters"], info_new["status"]) == (info_old["iters"],
                                                           info_old["status"])
        assert _bits(new._w) == _bits(old._w), k  # the iterate, warm start of the next
        assert _bits(new._u_prev) == _bits(old._u_prev)
        assert new._psi_prev == old._psi_prev
        clipped += bool(np.any(np.abs(np.abs(u_new) - new._u_max) < 1e-9))  # at the limit
    assert shifted > 10
    if settings.u_max is not None:
        assert clipped > 20, clipped  # the limits bound, not just passed through


def test_clip_keeps_a_nan_and_the_sign_of_zero() -> None:
    """A NaN move (a failed solve) stays NaN through the clips, as numpy's did; -0.0 too."""
    from controllers.hovercraft.nmpc import _clip

    for v in (math.nan, -0.0, 0.0, -3.0, 3.0, 0.25):
        ref = np.minimum(np.maximum(np.array([v]), np.array([-0.5])), np.array([0.5]))[0]
        assert _bits(np.array(_clip(v, -0.5, 0.5))) == _bits(np.array(ref))
