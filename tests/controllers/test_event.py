"""The event rules by hand (Eqs. 17, 21, L87) and the event-triggered NMPC in the offline loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.common.references import reference
from controllers.hovercraft.event import (
    EventSettings,
    EventTriggeredNMPC,
    next_horizon,
    output_deviation,
    threshold,
    triggered,
)
from controllers.hovercraft.model import initial_state, load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from controllers.hovercraft.simulate import plant_interval

# a calibration of the order calibrate.py finds for Case 1 (scenarios/etmpc/calib_*.json)
CAL = {"mu": 0.05, "L_p": 4.0, "eps": 0.9}


def test_threshold_is_the_gronwall_bound_at_sigma_steps():
    # 2 * 0.05 * exp(4.0 * 0.1 * (2 - 1)) = 0.1 * e^0.4
    assert threshold(2.0, 0.05, 4.0, 0.1) == pytest.approx(0.1 * 1.4918246976412703)
    assert threshold(1.0, 0.05, 4.0, 0.1) == pytest.approx(0.05)  # sigma = 1: eta = mu
    assert threshold(3.0, 0.01, 0.0, 0.1) == pytest.approx(0.03)  # no growth without L_p


def test_deviation_is_euclidean_with_the_heading_wrapped():
    assert output_deviation(np.array([3.0, 4.0, 0.0]), np.zeros(3)) == pytest.approx(5.0)
    # pi - 0.1 against -pi + 0.1 is 0.2 apart, not 2 pi - 0.2
    y = np.array([0.0, 0.0, math.pi - 0.1])
    assert output_deviation(y, np.array([0.0, 0.0, -math.pi + 0.1])) == pytest.approx(0.2)
    # only (x, y, psi) count: velocities in a state vector are ignored
    assert output_deviation(np.array([0, 0, 0, 9, 9, 9.0]), np.zeros(6)) == 0.0


def test_trigger_rule():
    h = 0.1
    assert triggered(0.2, 0.1, steps=1, plan_len=8, h=h, t_min=0.1)
    assert not triggered(0.05, 0.1, steps=1, plan_len=8, h=h, t_min=0.1)
    assert triggered(0.1, 0.1, steps=3, plan_len=8, h=h, t_min=0.1)  # >= eta fires
    # the Zeno guard: a large deviation before t_min does not fire
    assert not triggered(5.0, 0.1, steps=2, plan_len=8, h=h, t_min=0.3)
    assert triggered(5.0, 0.1, steps=3, plan_len=8, h=h, t_min=0.3)
    # the stored prediction used up: fire whatever the deviation
    assert triggered(0.0, 0.1, steps=8, plan_len=8, h=h, t_min=0.1)


def test_horizon_rule():
    err = np.array([0.9, 0.5, 0.2, 0.1])
    assert next_horizon(err, 0.3, 2, 8) == 3  # first step inside P_f is i = 3
    assert next_horizon(err, 0.95, 2, 8) == 2  # inside at once: the lower bound
    assert next_horizon(err, 0.05, 2, 16) == 16  # never inside: extend to Np_max (L136)
    # Eq. 22 (left): the new plan ends no earlier than the last (8 - 2 + 1 = 7)
    assert next_horizon(err, 0.3, 2, 8, n_prev=8, steps=2) == 7
    assert next_horizon(err, 0.3, 2, 8, n_prev=8, steps=8) == 3
    assert next_horizon(np.array([0.0]), 1.0, 4, 8) == 4


def test_settings_are_checked():
    with pytest.raises(ValueError, match="sigma"):
        EventSettings(mode="etmpc", sigma=0.5, mu=0.1)
    with pytest.raises(ValueError, match="mu must be > 0"):
        EventSettings(mode="etmpc")
    with pytest.raises(ValueError, match="mode"):
        EventSettings(mode="sometimes")
    with pytest.raises(ValueError, match="Np_max"):
        EventSettings(mode="eanmpc", mu=0.1, Np_min=10, Np_max=8)
    assert EventSettings(sigma=2.5, mu=0.1).n_min == 3  # ceil(sigma), L89


def _loop(ctrl, seconds: float, seed: int = 0):
    params = load_params()
    plant = plant_interval(dict(params, uncertainty=0.1, wind_on=1, wave_on=1), 0.1)
    x = np.array(initial_state(params))
    x[:2] += np.random.default_rng(seed).uniform(-0.05, 0.05, size=2)
    out = []
    for k in range(round(seconds / 0.1)):
        u, info = ctrl.make_step(0.1 * k, x)
        out.append((u.copy(), info))
        x = np.asarray(plant(x, u, 0.1 * k)).ravel()
    return out


def test_dmpc_mode_is_todays_dmpc():
    params, ref = load_params(), reference("case1")
    wrapped = _loop(EventTriggeredNMPC(NmpcSettings(), EventSettings(), params, ref), 5.0)
    plain = _loop(HovercraftNMPC(NmpcSettings(), params, reference("case1")), 5.0)
    assert all(info["event"] for _, info in wrapped)
    assert all(info["horizon"] == 8 for _, info in wrapped)
    np.testing.assert_allclose([u for u, _ in wrapped], [u for u, _ in plain], atol=1e-12)


def test_etmpc_holds_the_input_between_events():
    ctrl = EventTriggeredNMPC(NmpcSettings(), EventSettings(mode="etmpc", **CAL),
                              load_params(), reference("case1"))
    steps = _loop(ctrl, 20.0)
    events = [info["event"] for _, info in steps]
    assert events[0] and 0 < sum(events) < len(events)
    held = None
    for u, info in steps:
        if info["event"]:
            held = u
            assert "solve_ms" in info and "status" in info
        else:
            assert "solve_ms" not in info
            np.testing.assert_array_equal(u, held)
    assert all(info["eta"] == pytest.approx(threshold(2.0, 0.05, 4.0, 0.1)) for _, info in steps)
    # no gap longer than the stored prediction (8 samples)
    idx = [i for i, e in enumerate(events) if e]
    assert max(np.diff(idx)) <= 8


def test_sequence_applies_the_stored_plan():
    ctrl = EventTriggeredNMPC(NmpcSettings(),
                              EventSettings(mode="etmpc", apply="sequence", **CAL),
                              load_params(), reference("case1"))
    steps = _loop(ctrl, 10.0)
    changed = [not np.array_equal(steps[i][0], steps[i - 1][0])
               for i in range(1, len(steps)) if not steps[i][1]["event"]]
    assert changed and any(changed)  # between events the input follows the plan


def test_eanmpc_horizon_stays_in_bounds():
    ev = EventSettings(mode="eanmpc", Np_min=3, Np_max=12, **CAL)
    ctrl = EventTriggeredNMPC(NmpcSettings(), ev, load_params(), reference("case1"))
    steps = _loop(ctrl, 20.0)
    horizons = {info["horizon"] for _, info in steps}
    assert horizons <= set(range(3, 13))
    assert len(horizons) > 1  # it did adapt
    assert steps[0][1]["horizon"] == 12  # the first solve uses Np_max (nothing known yet)


def test_du_from_1_and_terminal_box_options():
    params, ref = load_params(), reference("case1")
    x = np.array(initial_state(params))
    base, _ = HovercraftNMPC(NmpcSettings(), params, ref).make_step(0.0, x)
    loose, _ = HovercraftNMPC(NmpcSettings(terminal_eps=1e3), params, ref).make_step(0.0, x)
    np.testing.assert_allclose(loose, base, atol=1e-6)  # a set that never binds changes nothing
    free, _ = HovercraftNMPC(NmpcSettings(du_from_1=True), params, ref).make_step(0.0, x)
    assert not np.allclose(free, base)  # no price on the first move: it moves more
    assert np.all(np.abs(free) >= np.abs(base) - 1e-9)
    with pytest.raises(ValueError, match="terminal_eps"):
        NmpcSettings(terminal_eps=0.0)
