"""The shooting OCP's Riccati step (controllers/common/kkt_functions.py `riccati_function`,
the hovercraft's ``qp_solver="kkt"``) against the QR step it replaces for the active sets it
covers: the same QP answer [x; mu] in other rounding, the QR kept for held later states,
and the same inputs in a closed loop where the limits bind. No timing is asserted
(benchmarks/bench_nmpc.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controllers.common.kkt_functions import riccati_function
from controllers.common.references import reference
from controllers.common.rti import ShootingOCP
from controllers.hovercraft.model import load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from controllers.hovercraft.simulate import closed_loop

SATURATING = NmpcSettings(Q=(1000.0, 1000.0, 10.0), R=(0.01, 0.01), R_du=(0.001, 0.001))
FAR_OFF = np.array([2.0, -1.0, 3.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def hover() -> HovercraftNMPC:
    return HovercraftNMPC(NmpcSettings(Np=20, qp_solver="kkt"), load_params(),
                          reference("case1"))


@pytest.mark.parametrize("n_held", [0, 3, 12, 40])
def test_riccati_step_is_the_qr_steps_answer(hover: HovercraftNMPC, n_held: int) -> None:
    """Stage 0's states and ``n_held`` random inputs held (40: every input), from a random
    point: x and the multipliers agree with the QR step's to rounding."""
    ocp = hover._ocp
    assert ocp is not None
    ric = riccati_function(hover._G, ocp.n, 0, ocp.i_s, ocp.i_c)
    rng = np.random.default_rng(n_held)
    held = np.zeros(ocp.nw)
    held[ocp.i_s[0]] = 1.0
    held[rng.choice(ocp.i_c.ravel(), size=n_held, replace=False)] = 1.0
    w, target = 0.3 * rng.normal(size=ocp.nw), rng.normal(size=ocp.nw)
    args = (w, np.zeros((0, ocp.n)), ocp.hdiag, rng.normal(size=ocp.nw))
    qr = np.asarray(ocp._kkt_fun.fn(*args, held, target)).ravel()
    lbw, ubw = np.full(ocp.nw, -np.inf), np.full(ocp.nw, np.inf)
    side = np.zeros(ocp.nw)
    out = np.asarray(ric(*args, lbw, ubw, held, target, side)).ravel()
    nw = ocp.nw
    scale = 1.0 + np.max(np.abs(qr))
    assert np.max(np.abs(out[:2 * nw] - qr)) < 1e-10 * scale
    assert np.all(out[:nw][held == 1.0] == target[held == 1.0])  # held: the target
    # no bound to break, no held bound's sign to check (side 0): settled, x the answer
    assert out[-1] == 1.0 and np.array_equal(out[2 * nw:3 * nw], out[:nw])
    # a bound the plan breaks: not settled
    lbw[ocp.i_c[5, 0]] = out[ocp.i_c[5, 0]] + 1.0
    out = np.asarray(ric(*args, lbw, ubw, held, target, side)).ravel()
    assert out[-1] == (1.0 if held[ocp.i_c[5, 0]] else 0.0)


def test_held_later_states_go_to_the_qr_and_the_loop_agrees() -> None:
    """Where the thrust limit binds (a held u state) the QR step answers, elsewhere the
    recursion: the same inputs as a controller whose every step is the QR's."""
    params, ref = load_params(), reference("case1")
    kkt = HovercraftNMPC(replace(SATURATING, qp_solver="kkt"), params, ref)
    qr_only = HovercraftNMPC(replace(SATURATING, qp_solver="kkt"), params, ref)
    ocp = qr_only._ocp
    assert ocp is not None and kkt._ocp is not None
    qr_only._ocp = ShootingOCP(qr_only._G, ocp.n, 0, ocp.hdiag, qp="kkt",
                               chained_bounds=True, compact=True, riccati=False)
    res = closed_loop(HovercraftNMPC(SATURATING, params, ref), ref, 8.0, params, x0=FAR_OFF)
    worst = 0.0
    for k in range(len(res.u)):
        u_prev = res.u[k - 1] if k else np.zeros(2)
        u, _ = kkt.make_step(float(res.t[k]), res.x[k], u_prev=u_prev)
        u_qr, _ = qr_only.make_step(float(res.t[k]), res.x[k], u_prev=u_prev)
        worst = max(worst, float(np.max(np.abs(u - u_qr))))
    assert worst < 1e-8
    assert kkt.qp_steps == qr_only.qp_steps
    ric = kkt._ocp.riccati_solves
    assert 0 < ric < kkt._ocp.kkt_solves and qr_only._ocp.riccati_solves == 0
