"""The hovercraft NMPC's ``qp_solver="kkt"`` (the shared KKT active-set step of
controllers/common/rti.py) against its HPIPM RTI on the same problems: a Case 1 closed loop,
one where the input and rate limits bind (against qpOASES too), and the forced fallback to
HPIPM. The KKT answer is the QP's optimum, HPIPM's is within its tolerance. No timing is
asserted (benchmarks/bench_nmpc.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import controllers.common.rti as rti
from controllers.common.references import reference
from controllers.hovercraft.__main__ import _parser
from controllers.hovercraft.model import initial_state, load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from controllers.hovercraft.simulate import SimResult, closed_loop

AGREE = 1e-5  # HPIPM's answer is the optimum to its tolerance; measured worst 2.2e-6
U_MAX = np.array([1.5, 2.0])
# aggressive weights from a far-off start: thrust and rate limits both bind
SATURATING = NmpcSettings(Q=(1000.0, 1000.0, 10.0), R=(0.01, 0.01), R_du=(0.001, 0.001))
FAR_OFF = np.array([2.0, -1.0, 3.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def params() -> dict[str, float]:
    return load_params()


def _replay_kkt(settings: NmpcSettings, params: dict[str, float], duration: float,
                x0: np.ndarray) -> tuple[HovercraftNMPC, SimResult, np.ndarray, int]:
    """The HPIPM RTI closes the loop; the KKT RTI answers the same problems (t_k, x_k,
    u_{k-1}) in order: its controller, the loop, its inputs and the number of samples its
    KKT step solved holding bounds other than z0."""
    ref = reference("case1")
    hp = HovercraftNMPC(replace(settings, qp_solver="hpipm"), params, ref)
    res = closed_loop(hp, ref, duration, params, x0=x0)
    kkt = HovercraftNMPC(replace(settings, qp_solver="kkt"), params, ref)
    out = np.zeros_like(res.u)
    u_prev, held = np.zeros(2), 0
    for k in range(len(res.u)):
        before = kkt.qp_steps["kkt"]
        out[k], info = kkt.make_step(float(res.t[k]), res.x[k], u_prev=u_prev)
        assert info["status"] == "success"
        if kkt.qp_steps["kkt"] > before:
            held += bool(np.any(kkt._ocp._active_lo | kkt._ocp._active_hi))
        u_prev = res.u[k]
    return kkt, res, out, held


def test_case1_loop_gives_the_hpipm_inputs(params: dict[str, float]) -> None:
    kkt, res, u_kkt, _ = _replay_kkt(NmpcSettings(), params, 30.0,
                                     np.array(initial_state(params)))
    assert all(s == "success" for s in res.status)
    np.testing.assert_allclose(u_kkt, res.u, rtol=0.0, atol=AGREE)
    assert kkt.qp_steps == {"kkt": len(res.u), "hpipm": 0}


def test_saturated_loop_gives_the_exact_qp_answer(params: dict[str, float]) -> None:
    """Where the limits bind, a tiny difference in the linearisation point grows through
    the aggressive weights, so each sample's QP is posed to the other solvers from the KKT
    controller's own warm start (``adopt``): qpOASES (an exact active-set solver) agrees
    to 1e-8 on the samples the KKT step solved; HPIPM to its tolerance, which is coarse
    on this ill-conditioned QP (measured worst 3.2e-4)."""
    ref = reference("case1")
    kkt = HovercraftNMPC(replace(SATURATING, qp_solver="kkt"), params, ref)
    exact = HovercraftNMPC(replace(SATURATING, qp_solver="qpoases"), params, ref)
    hp = HovercraftNMPC(SATURATING, params, ref)
    worst, held, n = {"qpoases": 0.0, "hpipm": 0.0}, 0, 100
    x, u_prev = FAR_OFF.copy(), np.zeros(2)
    res = closed_loop(HovercraftNMPC(SATURATING, params, ref), ref, n * 0.1, params, x0=x)
    for k in range(n):  # the HPIPM loop's problems, the KKT controller's warm starts
        t, x = float(res.t[k]), res.x[k]
        exact.adopt(kkt)
        hp.adopt(kkt)
        before = kkt.qp_steps["kkt"]
        u, info = kkt.make_step(t, x, u_prev=u_prev)
        u_exact, _ = exact.make_step(t, x, u_prev=u_prev)
        u_hp, _ = hp.make_step(t, x, u_prev=u_prev)
        assert info["status"] == "success"
        if kkt.qp_steps["kkt"] > before:
            worst["qpoases"] = max(worst["qpoases"], float(np.max(np.abs(u - u_exact))))
            held += bool(np.any(kkt._ocp._active_lo | kkt._ocp._active_hi))
        worst["hpipm"] = max(worst["hpipm"], float(np.max(np.abs(u - u_hp))))
        u_prev = res.u[k]
    du = np.diff(np.vstack([np.zeros(2), res.u]), axis=0)
    assert np.sum(np.abs(res.u[:, 0]) > U_MAX[0] - 1e-9) > 5  # the thrust limit binds
    assert np.sum(np.abs(du) > 0.5 - 1e-9) > 5  # and so does a rate limit
    assert worst["qpoases"] < 1e-8 and worst["hpipm"] < 1e-3, worst
    steps = kkt.qp_steps
    assert steps["kkt"] + steps["hpipm"] == n
    # measured: 47 of 100 by the KKT step (bounds held), the bang-bang transient by HPIPM
    assert held >= 20, steps


def test_active_set_that_does_not_settle_goes_to_hpipm(params: dict[str, float],
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """One active-set step cannot settle the cold start at the limits: HPIPM answers the
    same QP (the number HPIPM's own RTI gives), and the fallback is counted."""
    ref = reference("case1")
    monkeypatch.setattr(rti.ShootingOCP, "ACTIVE_SET_STEPS", 1)
    kkt = HovercraftNMPC(replace(SATURATING, qp_solver="kkt"), params, ref)
    u, info = kkt.make_step(0.0, FAR_OFF)
    assert info["status"] == "success" and kkt.qp_steps == {"kkt": 0, "hpipm": 1}
    u_hp, _ = HovercraftNMPC(SATURATING, params, ref).make_step(0.0, FAR_OFF)
    np.testing.assert_allclose(u, u_hp, rtol=0.0, atol=1e-9)


def test_settings_and_switch(params: dict[str, float]) -> None:
    hp = HovercraftNMPC(NmpcSettings(), params, reference("case1"))
    hp.make_step(0.0, np.zeros(6))
    assert hp.qp_steps == {"kkt": 0, "hpipm": 1} and not hp.wait_compiled(timeout=0.0)
    args = ["--link", "udp:127.0.0.1:1", "--binding", "b.toml"]
    assert _parser().parse_args(args).qp == "hpipm"  # the default keeps today's logs
    assert _parser().parse_args([*args, "--qp", "kkt"]).qp == "kkt"
    with pytest.raises(ValueError, match="qp_solver"):
        NmpcSettings(qp_solver="kkt2")
