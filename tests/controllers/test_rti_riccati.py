"""The shooting OCP's Riccati step (controllers/common/kkt_functions.py `riccati_function`,
the hovercraft's ``qp_solver="kkt"``) against the QR step it replaces for the active sets it
covers: the same QP answer [x; mu] in other rounding, the QR kept for held later states,
and the same inputs in a closed loop where the limits bind, through the generated C; its
answer output clipped; the QR's C used while the recursion's is not built. No timing is
asserted (benchmarks/bench_nmpc.py)."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from controllers.common import compiled as cc
from controllers.common.kkt_functions import riccati_function
from controllers.common.references import reference
from controllers.common.rti import ShootingOCP
from controllers.hovercraft.model import load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from controllers.hovercraft.simulate import closed_loop

SATURATING = NmpcSettings(Q=(1000.0, 1000.0, 10.0), R=(0.01, 0.01), R_du=(0.001, 0.001))
FAR_OFF = np.array([2.0, -1.0, 3.0, 0.0, 0.0, 0.0])
NO_GCC = shutil.which("gcc") is None


def _compiled(ctrl: HovercraftNMPC, riccati: bool = True) -> None:
    """Wait for ``ctrl``'s generated C and check it is what runs (skip without gcc)."""
    if NO_GCC:
        pytest.skip("no gcc: the steps run through CasADi (their C is tested where gcc is)")
    assert ctrl._ocp is not None and ctrl.wait_compiled(timeout=900)
    assert ctrl._ocp._kkt_fun is not None and ctrl._ocp._kkt_fun.compiled
    assert ctrl._ocp.riccati_compiled == riccati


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
    _compiled(kkt)
    _compiled(qr_only, riccati=False)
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


def _riccati_problem(ocp: ShootingOCP, seed: int) -> tuple:
    """A random point with stage 0's states and a few inputs held at a bound on the side
    their multipliers allow, and finite bounds that free variables break by less than the
    tolerance (half of it): a step that settles, whose answer must clip them."""
    rng = np.random.default_rng(seed)
    nw = ocp.nw
    held = np.zeros(nw)
    held[ocp.i_s[0]] = 1.0
    inputs = rng.choice(ocp.i_c.ravel(), size=8, replace=False)
    held[inputs] = 1.0
    w, target = 0.3 * rng.normal(size=nw), rng.normal(size=nw)
    args = (w, np.zeros((0, ocp.n)), ocp.hdiag, rng.normal(size=nw))
    lbw, ubw, side = np.full(nw, -np.inf), np.full(nw, np.inf), np.zeros(nw)
    assert ocp._ric_fun is not None
    out = np.asarray(ocp._ric_fun.fn(*args, lbw, ubw, held, target, side)).ravel()
    x, mu = out[:nw], out[nw:2 * nw]
    lbw[ocp.i_s[0]] = ubw[ocp.i_s[0]] = target[ocp.i_s[0]]  # the measured state: fixed
    upper = inputs[mu[inputs] < 0.0]  # held at the upper bound: mu <= 0 is right
    lower = inputs[mu[inputs] >= 0.0]
    ubw[upper], lbw[upper], side[upper] = target[upper], target[upper] - 1.0, 1.0
    lbw[lower], ubw[lower], side[lower] = target[lower], target[lower] + 1.0, -1.0
    free = np.flatnonzero(held == 0.0)
    tol = 1e-9 * (1.0 + np.abs(x))
    below, above = free[::3], free[1::3]  # x under lbw, over ubw, by half the tolerance
    lbw[below], ubw[below] = x[below] + 0.5 * tol[below], np.inf
    ubw[above], lbw[above] = x[above] - 0.5 * tol[above], -np.inf
    return args, lbw, ubw, held, target, side, x, below, above


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("through", ["casadi", "c"])
def test_the_answer_is_clipped_and_held_at_the_targets(hover: HovercraftNMPC, seed: int,
                                                      through: str) -> None:
    """Free variables over their bounds by less than the tolerance: the step settles, its
    answer is x clipped to the bounds (those exactly at them) and the held variables
    exactly at their targets, through CasADi and through the generated C."""
    ocp = hover._ocp
    assert ocp is not None and ocp._ric_fun is not None
    if through == "c":
        _compiled(hover)
    args, lbw, ubw, held, target, side, x, below, above = _riccati_problem(ocp, seed)
    f = ocp._ric_fun if through == "c" else ocp._ric_fun.fn
    out = np.asarray(f(*args, lbw, ubw, held, target, side)).ravel().copy()
    nw = ocp.nw
    np.testing.assert_array_equal(out[:nw], x)  # the bounds do not move the plan
    answer, hb = out[2 * nw:3 * nw], held == 1.0
    assert out[-1] == 1.0  # within the tolerance: settled
    assert below.size and above.size and np.all(x[below] < lbw[below]) and \
        np.all(x[above] > ubw[above])
    assert np.array_equal(answer[below], lbw[below])
    assert np.array_equal(answer[above], ubw[above])
    assert np.array_equal(answer[hb], target[hb])
    rest = np.ones(nw, dtype=bool)
    rest[below] = rest[above] = False
    rest[hb] = False
    assert np.array_equal(answer[rest], x[rest])
    # the OCP's step returns that answer (a new array, not the C's buffer)
    w, par, h, g = args
    equal = lbw == ubw
    at_lo, at_hi = hb & (side < 0), hb & (side > 0)
    ocp._warm_steps = set()  # a new sample's first step (as ``_kkt_step`` starts one)
    got, settled, _, _ = ocp._kkt_once(w, par, h, g, lbw, ubw, equal, at_lo, at_hi, hb,
                                       target)
    assert settled and got is not None and np.array_equal(got, answer)


def test_the_qr_c_runs_until_the_recursions_c_lands(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """The QR's C in use, the recursion's still building (another process's lock): every
    step goes to the QR's C, none to the recursion through CasADi; once its library lands
    the next sample picks it up without having called it. Without any C the recursion
    takes its sets (through CasADi each costs about the same)."""
    params, ref = load_params(), reference("case1")
    ctrl = HovercraftNMPC(NmpcSettings(Np=20, qp_solver="kkt"), params, ref)
    _compiled(ctrl)
    ocp = ctrl._ocp
    assert ocp is not None and ocp._ric_fun is not None and ocp._ric_fun._so is not None
    built = ocp._ric_fun._so
    cc._lock(tmp_path / built.name).touch()  # "another process is building it"
    ocp._ric_fun = cc.LazyCompiled(ocp._ric_fun.fn, build_dir=tmp_path)
    monkeypatch.setattr(cc, "POLL_S", 0.0)  # a look at every step (once a second in use)
    assert not ocp._ric_fun.compiled and not list(tmp_path.glob("*.so"))
    # the KKT step runs as C (the QR's) with the recursion's not there (what the benchmark
    # reports as kkt_compiled)
    assert ctrl.wait_compiled(timeout=0.0) and not ocp.riccati_compiled
    res = closed_loop(HovercraftNMPC(NmpcSettings(Np=20), params, ref), ref, 1.0, params,
                      x0=FAR_OFF)
    for k in range(5):
        ctrl.make_step(float(res.t[k]), res.x[k], u_prev=res.u[k - 1] if k else np.zeros(2))
    assert ocp.kkt_solves >= 5 and ocp.riccati_solves == 0 and ocp._ric_fun._calls == 0
    shutil.copy(built, tmp_path / built.name)  # that build lands
    for k in range(5, 10):
        ctrl.make_step(float(res.t[k]), res.x[k], u_prev=res.u[k - 1])
    assert ocp.riccati_compiled and ocp.riccati_solves > 0 and ocp._ric_fun._calls == 0
    monkeypatch.setenv("HILBENCH_NO_CODEGEN", "1")
    plain = HovercraftNMPC(NmpcSettings(Np=20, qp_solver="kkt"), params, ref)
    assert plain._ocp is not None and not plain.wait_compiled(timeout=0.0)
    for k in range(5):
        plain.make_step(float(res.t[k]), res.x[k], u_prev=res.u[k - 1] if k else np.zeros(2))
    assert plain._ocp.riccati_solves > 0 and not plain._ocp.riccati_compiled
