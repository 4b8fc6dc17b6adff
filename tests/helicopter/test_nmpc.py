"""The online NMPC of the comparison: bounded inputs, hover is its fixed point."""

from __future__ import annotations

import numpy as np

from controllers.helicopter.model import load_params
from controllers.helicopter.nmpc import OnlineNmpc


def test_hover_is_a_fixed_point_and_inputs_respect_bounds() -> None:
    P = load_params()  # noqa: N806
    n = OnlineNmpc(P)
    x = np.zeros(12)
    x[2] = -1.0
    still = n.horizon_reference(x[[0, 1, 2, 8]], np.zeros(4), x[[0, 1, 2, 8]], np.zeros(4),
                                1.0, 1.0)
    u, _ = n.solve(x, still, np.zeros(6))
    assert np.abs(u).max() < 1e-9
    step = n.horizon_reference(x[[0, 1, 2, 8]], np.zeros(4), np.array([5.0, 0.0, -1.0, 0.0]),
                               np.zeros(4), 1.0, 1.0)
    for _ in range(3):
        u, _ = n.solve(x, step, np.zeros(6))
    umax = np.array([P["lat_max"], P["lon_max"], P["col_max"], P["ped_max"]])
    assert np.all(np.abs(u) <= umax + 1e-9) and np.abs(u[1]) > 0.01  # it pitches towards x
