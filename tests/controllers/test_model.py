"""Nominal model: parameter loading, right-hand side at hand-computed points, RK4 map."""

import math

import numpy as np
import pytest

from controllers.common.integrators import rk4_step
from controllers.hovercraft.model import initial_state, load_params, nominal_rhs


@pytest.fixture(scope="module")
def p() -> dict[str, float]:
    return load_params()


def test_load_params_has_values_and_initial_state(p: dict[str, float]) -> None:
    assert p["m"] == 2.5
    assert p["tau_u_max"] == 1.5 and p["tau_r_max"] == 2.0
    assert initial_state(p) == [0.0, 0.5, 0.0, 0.0, 0.0, 0.0]


def test_rhs_pure_surge(p: dict[str, float]) -> None:
    f = nominal_rhs(p)
    xdot = np.asarray(f([0, 0, 0, 1.0, 0, 0], [0, 0])).ravel()
    # x' = u = 1; u' = (-Xu - Xuu) / m = (-0.5 - 1.0) / 2.5 = -0.6
    np.testing.assert_allclose(xdot, [1.0, 0.0, 0.0, -0.6, 0.0, 0.0], atol=1e-12)


def test_rhs_general_point(p: dict[str, float]) -> None:
    f = nominal_rhs(p)
    x = [1.0, 2.0, math.pi / 2, 0.5, 0.2, 0.3]
    xdot = np.asarray(f(x, [1.0, 0.1])).ravel()
    # heading north-east rotated by 90 deg: x' = -v, y' = u
    # u' = v r + (-Xu u - Xuu u|u| + tau_u)/m = 0.06 + (-0.25 - 0.25 + 1)/2.5 = 0.26
    # v' = -u r + (-Yv v - Yvv v|v|)/m = -0.15 + (-0.2 - 0.08)/2.5 = -0.262
    # r' = (-Nr r - Nrr r|r| + tau_r)/Jz = (-0.015 - 0.0045 + 0.1)/Jz
    expected = [-0.2, 0.5, 0.3, 0.26, -0.262, 0.0805 / p["Jz"]]
    np.testing.assert_allclose(xdot, expected, atol=1e-12)


@pytest.mark.parametrize("i", [3, 4, 5])
def test_rhs_damping_is_odd_in_each_velocity(p: dict[str, float], i: int) -> None:
    # one velocity at a time (the Coriolis terms couple pairs and are even under a flip)
    f = nominal_rhs(p)
    x = np.zeros(6)
    x[i] = 0.7
    a = np.asarray(f(x, [0, 0])).ravel()
    b = np.asarray(f(-x, [0, 0])).ravel()
    np.testing.assert_allclose(a, -b, atol=1e-12)
    assert a[i] < 0.0  # damping opposes the motion


def test_rk4_matches_fine_integration(p: dict[str, float]) -> None:
    f = nominal_rhs(p)
    coarse = rk4_step(f, 0.1, 2)
    fine = rk4_step(f, 0.1, 200)
    x0, u = [0.0, 0.5, 0.3, 0.4, 0.1, 0.5], [1.0, 0.5]
    # 2 substeps of 50 ms: the fast yaw mode (Jz / (Nr + 2 Nrr |r|) ~ 0.3 s here) is the
    # largest error, a few 1e-4 rad/s
    np.testing.assert_allclose(
        np.asarray(coarse(x0, u)).ravel(), np.asarray(fine(x0, u)).ravel(), atol=1e-3
    )
    with pytest.raises(ValueError, match="substeps"):
        rk4_step(f, 0.1, 0)
