"""The NMHE's active-set steps on the states-only system (``reduced``, controllers/common/
rti.py): the same answers to the last bit as the KKT steps alone, from fewer KKT solves,
the same samples sent to HPIPM when the steps do not settle; a G whose inputs are not
additive noise is refused."""

from __future__ import annotations

import numpy as np
import pytest

import controllers.common.rti as rti
from controllers.field_robot.control import DT, FieldNMHE, N
from controllers.field_robot.model import shooting_map


def _stream(n: int) -> list[tuple[np.ndarray, float]]:
    """Measurements of a robot turning with kappa = 1, its bound: the estimate's random
    walk keeps meeting it (the samples of several active-set steps)."""
    rng = np.random.default_rng(7)
    x, out = np.zeros(3), []
    for k in range(n):
        r = 0.09 * np.sin(0.05 * k)
        z = np.array([x[0], x[1], 1.0, r]) + rng.normal(0, [0.03, 0.03, 0.05, 0.0175])
        out.append((z, r))
        x = x + DT * np.array([np.cos(x[2]), np.sin(x[2]), r])
    return out


def _pair() -> tuple[FieldNMHE, FieldNMHE]:
    a, b = FieldNMHE(reduced=False), FieldNMHE(reduced=True)
    for m in (a, b):
        m.ocp.wait_compiled()
    assert b.ocp._red_fun is not None
    b.ocp._red_fun.wait()
    return a, b


def _run_both(a: FieldNMHE, b: FieldNMHE, n: int) -> None:
    for z, r in _stream(n):
        xa, ia = a.make_step(z, r)
        xb, ib = b.make_step(z, r)
        np.testing.assert_array_equal(xa, xb)
        np.testing.assert_array_equal(a._w, b._w)
        assert ia["status"] == ib["status"]


def test_reduced_steps_give_the_kkt_answer_bit_for_bit() -> None:
    a, b = _pair()
    _run_both(a, b, 120)
    assert b.ocp.reduced_solves > 10  # samples of several steps were met
    assert a.ocp.steps == b.ocp.steps
    assert b.ocp.kkt_solves < a.ocp.kkt_solves - 10


def test_the_same_samples_go_to_hpipm(monkeypatch: pytest.MonkeyPatch) -> None:
    """The steps on the states-only system count as the KKT steps they stand for."""
    monkeypatch.setattr(rti.ShootingOCP, "ACTIVE_SET_STEPS", 3)
    a, b = _pair()
    _run_both(a, b, 120)
    assert a.ocp.steps == b.ocp.steps and b.ocp.steps["hpipm"] > 0


def test_reduced_needs_additive_noise() -> None:
    with pytest.raises(ValueError, match="f\\(s, par\\) \\+ c"):
        rti.ShootingOCP(shooting_map(DT, 2, noise=False), N, 3, np.ones(4 * N + 3),
                        reduced=True)


def test_reduced_steps_without_gcc(monkeypatch: pytest.MonkeyPatch) -> None:
    """CasADi's own evaluation of both steps (no generated C): the same answers too."""
    monkeypatch.setenv("HILBENCH_NO_CODEGEN", "1")
    a, b = FieldNMHE(reduced=False), FieldNMHE(reduced=True)
    assert b.ocp._red_fun is not None and not b.ocp._red_fun.compiled
    _run_both(a, b, 60)
    assert b.ocp.reduced_solves > 0 and a.ocp.steps == b.ocp.steps
