"""The closed form: gains, stability, and the analytic optimum against numerical optimisation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from controllers.helicopter.enmpc import RHO, EnmpcSettings, build_step, lie_terms, taylor_gains
from controllers.helicopter.model import load_params


@pytest.mark.parametrize("rho", [2, 3, 4, 5])
def test_closed_loop_chain_is_hurwitz(rho: int) -> None:
    """e^(rho) = -K [e .. e^(rho-1)]: Az of Eq. 61 is Hurwitz for r = 4, T = 4 s."""
    k = taylor_gains(rho, 4, 4.0)
    assert np.roots(np.r_[1.0, k[::-1]]).real.max() < 0.0


def _cost(v: ca.SX, e: np.ndarray, rho: int, r: int, T: float) -> ca.SX:  # noqa: N803
    """1/2 int_0^T (Taylor error)^2 by Gauss-Legendre quadrature (the cost of Eq. 33)."""
    from math import factorial
    xs, ws = np.polynomial.legendre.leggauss(40)
    tau = 0.5 * T * (xs + 1.0)
    total = 0
    for t, w in zip(tau, ws, strict=True):
        err = sum(t ** k / factorial(k) * e[k] for k in range(rho))
        err = err + sum(t ** (rho + j) / factorial(rho + j) * v[j] for j in range(r + 1))
        total = total + 0.25 * T * w * err ** 2
    return total


@pytest.mark.parametrize("rho", [2, 4])
def test_gain_is_the_optimum_of_the_taylor_cost(rho: int) -> None:
    """The first free derivative at the numerical optimum equals -K e (Eq. 38) for a few e."""
    rng = np.random.default_rng(1)
    for _ in range(3):
        e = rng.normal(size=rho)
        v = ca.SX.sym("v", 5)
        solver = ca.nlpsol("s", "ipopt", {"x": v, "f": _cost(v, e, rho, 4, 4.0)},
                           {"print_time": False, "ipopt.print_level": 0, "ipopt.tol": 1e-12})
        x_opt = np.asarray(solver(x0=np.zeros(5))["x"]).ravel()
        assert x_opt[0] == pytest.approx(-taylor_gains(rho, 4, 4.0) @ e, rel=1e-4, abs=1e-6)


def test_control_law_puts_the_optimum_in_the_top_derivatives() -> None:
    """At a few states, u~ of the CasADi Function makes y^(rho) = M + A u~ equal -K M_r + W~_1:
    the closed form of Eq. 38 solves the affine system for the optimal top derivatives."""
    P = load_params()  # noqa: N806
    fn = build_step(EnmpcSettings(), P)
    lie = lie_terms(P)
    rng = np.random.default_rng(2)
    for _ in range(3):
        X = np.zeros(14)  # noqa: N806
        X[:12] = rng.normal(scale=0.1, size=12)
        W = rng.normal(scale=0.1, size=18)  # noqa: N806
        ut = np.asarray(fn(X, W, np.zeros(4), np.zeros(6), 0.0)[0]).ravel()
        D, M, A = (np.asarray(a) for a in lie(X, np.zeros(3)))  # noqa: N806
        top = M.ravel() + A @ ut
        refs = [W[0:5], W[5:10], W[10:15], W[15:18]]
        row = 0
        for i, rho in enumerate(RHO):
            e = D.ravel()[row:row + rho] - refs[i][:rho]
            assert top[i] - refs[i][rho] == pytest.approx(-taylor_gains(rho, 4, 4.0) @ e,
                                                          abs=1e-9)
            row += rho


def test_a_is_invertible_at_hover() -> None:
    _, _, A = lie_terms(load_params())(np.r_[np.zeros(12), 0.0, 0.0], np.zeros(3))  # noqa: N806
    assert abs(np.linalg.det(np.asarray(A))) > 1e-3


def test_generated_code_equals_the_casadi_function() -> None:
    """The process calls the generated C; it must give the Function's numbers."""
    from controllers.helicopter.runtime import compile_step
    fn = build_step(EnmpcSettings(), load_params())
    cf = compile_step(fn)
    if cf is None:
        pytest.skip("no gcc")
    rng = np.random.default_rng(3)
    for _ in range(3):
        args = (rng.normal(scale=0.1, size=14), rng.normal(scale=0.1, size=18),
                rng.normal(size=4), rng.normal(size=6), 1.0)
        for got, want in zip(cf(*args), fn(*args), strict=True):
            assert np.allclose(got, np.asarray(want).ravel(), rtol=1e-12, atol=1e-12)


def test_generated_outputs_outlive_the_next_call() -> None:
    """The controller keeps xi and z from one sample to the next: the next call must not
    write over them (the common helper returns views unless asked for copies)."""
    from controllers.helicopter.runtime import compile_step
    fn = build_step(EnmpcSettings(), load_params())
    cf = compile_step(fn)
    if cf is None:
        pytest.skip("no gcc")
    rng = np.random.default_rng(4)
    first = cf(rng.normal(scale=0.1, size=14), rng.normal(scale=0.1, size=18), np.zeros(4),
               np.zeros(6), 1.0)
    kept = [o.copy() for o in first]
    cf(rng.normal(scale=0.1, size=14), rng.normal(scale=0.1, size=18), np.ones(4),
       np.ones(6), 1.0)
    for was, now in zip(kept, first, strict=True):
        assert np.array_equal(was, now)
