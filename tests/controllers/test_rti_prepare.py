"""The RTI's preparation / feedback split (`HovercraftNMPC.prepare`) gives the full path's
numbers bit for bit: two controllers fed the same seeded samples, one preparing after each
step, the other never; u, the iterate, status, iterations and the cost compared every
sample, on a stream where the prediction holds and where it misses (a lost sample, a time
off the lockstep grid, a shift of several intervals, an input override, a heading jump onto
another branch, a reset, a preparation left unused)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from controllers.common.references import parse_reference
from controllers.hovercraft.model import load_params
from controllers.hovercraft.nmpc import NU, NZ, HovercraftNMPC, NmpcSettings


def _pair(**kw) -> tuple[HovercraftNMPC, HovercraftNMPC]:
    params, settings = load_params(), NmpcSettings(**kw)
    return (HovercraftNMPC(settings, params, parse_reference("case1")),
            HovercraftNMPC(settings, params, parse_reference("case1")))


def _same(a: tuple, b: tuple, split: HovercraftNMPC, full: HovercraftNMPC) -> None:
    (ua, ia), (ub, ib) = a, b
    assert ua.tobytes() == ub.tobytes()
    assert split._w is not None and full._w is not None
    assert split._w.tobytes() == full._w.tobytes()
    for key in ("status", "iters", "cost"):
        assert ia[key] == ib[key]


def test_the_split_linearisation_is_the_full_one_bit_for_bit() -> None:
    """A's nonzeros and b from the two halves equal the one Function's, on random w, and
    the stages after the first do not depend on node 0 (structurally)."""
    split, _ = _pair()
    rti = split._rti
    assert rti is not None and rti.splits
    rest = rti._keep[2][1]
    w_sym = rest.sx_in(0)
    assert not any(ca.depends_on(e, w_sym[:NZ + NU]) for e in rest.call([w_sym]))
    rng = np.random.default_rng(3)
    for _ in range(50):
        w = rng.normal(0.0, 1.0, split._nw)
        a_full, b_full = (np.asarray(ca.DM(m).nonzeros()) for m in split._full_lin()(w))
        rti.prepare(w)
        rti._w[:] = w
        rti._first_eval()
        assert rti._a.tobytes() == a_full.tobytes()
        assert rti._b.tobytes() == b_full.tobytes()


@pytest.mark.parametrize("seed", [1, 2])
def test_prepared_steps_match_the_full_path_on_a_seeded_stream(seed: int) -> None:
    split, full = _pair()
    rng = np.random.default_rng(seed)
    x = np.array([0.0, 0.0, 0.78, 0.3, 0.0, 0.0])
    us, fed, misses = 100000, 0, dict.fromkeys(("time", "shift", "override", "branch",
                                                 "reset", "unused"), 0)
    for k in range(420):
        x = x + rng.normal(0.0, 0.02, 6)
        kind = k % 23
        t_us, shift, u_prev, xs = us * k, 1, None, x.copy()
        if kind == 5:
            t_us += us  # a lost sample: another time than predicted
            misses["time"] += 1
        elif kind == 7:
            t_us += 1234  # off the lockstep grid
            misses["time"] += 1
        elif kind == 9:
            shift = 3
            misses["shift"] += 1
        elif kind == 11:
            u_prev = rng.normal(0.0, 0.3, 2)
            misses["override"] += 1
        elif kind == 13:
            xs[2] += 3.5 * (1 if k % 2 else -1)  # the heading past pi off the plan's
            misses["branch"] += 1
        elif kind == 17:
            split.reset()
            full.reset()
            misses["reset"] += 1
        t = t_us * 1e-6
        _same(split.make_step(t, xs, u_prev=u_prev, shift=shift),
              full.make_step(t, xs, u_prev=u_prev, shift=shift), split, full)
        fed += 1
        if kind == 19:
            misses["unused"] += 1  # no preparation at all this time
            continue
        split.prepare()
        if kind == 21:
            split.prepare()  # prepared twice: the second replaces the first
    assert fed == 420 and all(misses.values())
    assert 300 < split.prepared_steps < 400 and full.prepared_steps == 0
    assert split.qp_steps == full.qp_steps


def test_a_prepared_guess_is_dropped_when_the_plan_changes() -> None:
    """`adopt` (the adaptive horizon's switch) or a reset after `prepare`: the full path."""
    split, full = _pair()
    other, _ = _pair()
    x = np.array([0.0, 0.0, 0.78, 0.3, 0.0, 0.0])
    for k in range(30):
        other.make_step(0.1 * k, x)
    for k in range(20):
        t = k * 100000 * 1e-6
        _same(split.make_step(t, x), full.make_step(t, x), split, full)
        split.prepare()
        if k == 10:
            split.adopt(other)
            full.adopt(other)


@pytest.mark.parametrize("kw", [dict(rti_iters=3), dict(terminal_eps=0.5),
                                dict(qp_solver="qrqp")])
def test_no_preparation_where_it_does_not_apply(kw: dict) -> None:
    """Several iterations, a terminal set, another QP solver: prepare does nothing."""
    split, full = _pair(**kw)
    x = np.array([0.0, 0.0, 0.78, 0.3, 0.0, 0.0])
    for k in range(10):
        t = k * 100000 * 1e-6
        _same(split.make_step(t, x), full.make_step(t, x), split, full)
        split.prepare()
        assert split._prep is None
