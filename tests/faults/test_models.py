"""The fault and event models against hand-computed values (hil/faults.py, docs/faults.md)."""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from hil.faults import Event, Fault, FaultSet, noise_rng

DT = 0.01


def act(kind: str, signal: str = "u", index: int = 0, **kw) -> Fault:
    return Fault("actuator_faults", index, signal, kind, **kw)


def sens(kind: str, signal: str = "x", index: int = 0, **kw) -> Fault:
    return Fault("sensor_faults", index, signal, kind, **kw)


def run_actuator(fs: FaultSet, inputs: list[float], dt: float = DT) -> list[float]:
    """One call per plant step, t = k dt, as the loop does."""
    return [fs.actuators(k * dt, {"u": u}, dt)["u"] for k, u in enumerate(inputs)]


def run_sensor(fs: FaultSet, inputs: list[float], period: float = 0.1) -> list[float]:
    return [fs.sensors(k * period, {"x": x})["x"] for k, x in enumerate(inputs)]


# --- actuator faults ---------------------------------------------------------------------

def test_lag_step_response_is_the_exact_discretisation():
    tau = 0.1
    fs = FaultSet([act("lag", tau=tau)])
    out = run_actuator(fs, [0.0] * 10 + [1.0] * 60)
    assert out[:10] == [0.0] * 10
    for n in (0, 1, 9, 49):  # y at step 10 + n: the step held over n + 1 plant steps
        assert out[10 + n] == pytest.approx(1.0 - math.exp(-(n + 1) * DT / tau), abs=1e-12)


def test_lag_state_resets_after_the_window():
    fs = FaultSet([act("lag", tau=1.0, end=0.5)])
    out = run_actuator(fs, [1.0] * 100)  # the lag starts from the first input: no transient
    assert out[:50] == pytest.approx([1.0] * 50)
    fs = FaultSet([act("lag", tau=1.0, start=0.2, end=0.5)])
    out = run_actuator(fs, [0.0] * 20 + [1.0] * 80)
    assert out[20] == pytest.approx(1.0 - math.exp(-DT))
    assert out[49] < 0.3 and out[50:] == [1.0] * 50


def test_rate_limit_ramps_at_the_rate_and_starts_from_the_previous_value():
    fs = FaultSet([act("rate_limit", rate=2.0)])
    out = run_actuator(fs, [0.0] + [1.0] * 80)
    assert out[1] == pytest.approx(0.02)
    assert (out[30] - out[10]) / (20 * DT) == pytest.approx(2.0)
    assert out[50] == pytest.approx(1.0) and out[80] == 1.0
    # a window starting mid-run limits changes from the value the step before it
    fs = FaultSet([act("rate_limit", rate=1.0, start=0.1, end=0.3)])
    out = run_actuator(fs, [0.5] * 10 + [-0.5] * 30)
    assert out[10] == pytest.approx(0.49) and out[19] == pytest.approx(0.40)
    assert out[30] == -0.5  # after the end: nominal at once


def test_stuck_holds_the_value_at_its_start_or_the_given_one():
    ramp = [k * DT for k in range(100)]
    out = run_actuator(FaultSet([act("stuck", start=0.2, end=0.6)]), ramp)
    assert out[19] == pytest.approx(0.19) and out[20:60] == [pytest.approx(0.2)] * 40
    assert out[60] == pytest.approx(0.6)
    out = run_actuator(FaultSet([act("stuck", value=-0.3, start=0.2)]), ramp)
    assert out[20:] == [-0.3] * 80


def test_saturation_clips_only_inside_its_window():
    out = run_actuator(FaultSet([act("saturation", limits=(-0.8, 0.8), start=0.1, end=0.2)]),
                       [1.0] * 30)
    assert out[:10] == [1.0] * 10 and out[10:20] == [0.8] * 10 and out[20:] == [1.0] * 10


@pytest.mark.parametrize("kind, value, inside", [("bias", 0.25, 1.25), ("gain", 0.6, 0.6)])
def test_bias_and_gain_windows_on_and_off(kind, value, inside):
    # start 1.0 and end 2.0 hit exactly although t = k * 0.1 is not (EPS in the comparison)
    fs = FaultSet([act(kind, value=value, start=1.0, end=2.0)])
    out = [fs.actuators(k * 0.1, {"u": 1.0}, 0.1)["u"] for k in range(30)]
    assert out[:10] == [1.0] * 10
    assert out[10:20] == [pytest.approx(inside)] * 10
    assert out[20:] == [1.0] * 10


def test_faults_compose_in_declaration_order_and_leave_other_signals_alone():
    bias_then_gain = FaultSet([act("bias", value=1.0), act("gain", index=1, value=2.0)])
    gain_then_bias = FaultSet([act("gain", value=2.0), act("bias", index=1, value=1.0)])
    assert bias_then_gain.actuators(0.0, {"u": 1.0, "w": 5.0}, DT) == {"u": 4.0, "w": 5.0}
    assert gain_then_bias.actuators(0.0, {"u": 1.0}, DT) == {"u": 3.0}


def test_actuator_events_apply_after_faults_whatever_the_order_in_the_file():
    event = Event(0, 0.0, "actuators", "u", "gain", 2.0)
    fs = FaultSet([act("saturation", limits=(-1.0, 1.0))], [event])
    assert fs.actuators(0.0, {"u": 0.8}, DT)["u"] == pytest.approx(1.6)  # not 1.0


# --- sensor faults -----------------------------------------------------------------------

def test_noise_statistics_and_seeding():
    n, sigma = 20000, 0.5
    draws = np.array(run_sensor(FaultSet([sens("noise", sigma=sigma)], seed=7), [2.0] * n)) - 2
    assert abs(draws.mean()) < 4 * sigma / math.sqrt(n)
    assert abs(draws.std() - sigma) < 4 * sigma / math.sqrt(2 * n)
    # the documented seeding: SeedSequence([seed, crc32(signal), index]), one draw per sample
    rng = np.random.default_rng(np.random.SeedSequence([7, zlib.crc32(b"x"), 0]))
    assert draws[:100] == pytest.approx(rng.normal(0.0, sigma, 100), abs=1e-12)
    assert noise_rng(7, "x", 0).normal() == np.random.default_rng(
        np.random.SeedSequence([7, zlib.crc32(b"x"), 0])).normal()


def test_same_seed_same_draws_other_faults_do_not_shift_them():
    def x_draws(seed: int, faults: list[Fault]) -> list[float]:
        fs = FaultSet(faults, seed=seed)
        return [fs.sensors(k * 0.1, {"x": 0.0, "y": 0.0})["x"] for k in range(50)]

    alone = x_draws(3, [sens("noise", sigma=1.0)])
    assert alone == x_draws(3, [sens("noise", sigma=1.0)])
    others = [sens("noise", sigma=1.0), sens("noise", "y", 1, sigma=2.0),
              sens("dropout", "y", 2, start=1.0)]
    assert alone == x_draws(3, others)
    assert alone != x_draws(4, [sens("noise", sigma=1.0)])
    fs = FaultSet([sens("noise", sigma=1.0), sens("noise", "y", 1, sigma=1.0)], seed=3)
    sample = fs.sensors(0.0, {"x": 0.0, "y": 0.0})
    assert sample["x"] != sample["y"]  # another signal gets another stream


def test_dropout_holds_the_last_published_value():
    fs = FaultSet([sens("dropout", start=0.3, end=0.6)])
    out = run_sensor(fs, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    assert out == [1.0, 2.0, 3.0, 3.0, 3.0, 3.0, 7.0, 8.0]
    fs = FaultSet([sens("dropout")])  # from the first sample: it is published, then held
    assert run_sensor(fs, [1.0, 2.0, 3.0]) == [1.0, 1.0, 1.0]


@pytest.mark.parametrize("rate_hz, updates", [(3.0, [0, 4, 8, 12]), (2.0, [0, 5, 10, 15])])
def test_reduced_rate_updates_once_per_period_of_sample_time(rate_hz, updates):
    fs = FaultSet([sens("reduced_rate", rate_hz=rate_hz)])
    times = [k * 0.1 for k in range(16)]
    out = run_sensor(fs, times)
    changed = [k for k in range(16) if k == 0 or out[k] != out[k - 1]]
    assert changed == updates
    assert all(out[k] == times[max(u for u in updates if u <= k)] for k in range(16))


def test_reduced_rate_window_starts_with_an_update_and_ends_at_nominal():
    fs = FaultSet([sens("reduced_rate", rate_hz=1.0, start=0.25, end=0.85)])
    out = run_sensor(fs, list(range(10)))
    assert out == [0, 1, 2, 3, 3, 3, 3, 3, 3, 9]


def test_sensor_bias_and_state_events_after_faults():
    fs = FaultSet([sens("bias", value=0.5, start=0.2)],
                  [Event(0, 0.4, "state", "x", "set", 9.0, duration=0.2)])
    assert run_sensor(fs, [1.0] * 8) == [1.0, 1.0, 1.5, 1.5, 9.0, 9.0, 1.5, 1.5]


# --- events ------------------------------------------------------------------------------

def test_event_set_bias_gain_last_their_duration():
    events = [Event(0, 1.0, "actuators", "u", "set", 5.0, duration=1.0),
              Event(1, 3.0, "actuators", "u", "bias", -1.0, duration=1.0),
              Event(2, 5.0, "actuators", "u", "gain", 0.5)]
    fs = FaultSet([], events)
    out = [fs.actuators(k * 0.5, {"u": 2.0}, 0.5)["u"] for k in range(14)]
    assert out == [2.0, 2.0, 5.0, 5.0, 2.0, 2.0, 1.0, 1.0, 2.0, 2.0] + [1.0] * 4


def test_ramp_goes_from_the_current_value_to_the_target_and_holds():
    fs = FaultSet([], [Event(0, 1.0, "actuators", "u", "ramp", 3.0, duration=2.0)])
    out = {t: fs.actuators(t, {"u": 1.0 if t < 1.5 else 7.0}, 0.5)["u"]
           for t in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 10.0)}
    assert out == {0.5: 1.0, 1.0: 1.0, 1.5: 1.5, 2.0: 2.0, 2.5: 2.5, 3.0: 3.0, 4.0: 3.0,
                   10.0: 3.0}  # from the value at t = 1 s, whatever the input does after


def test_parameter_events_report_only_changes_and_restore_the_start_value():
    events = [Event(0, 1.0, "parameters", "wind", "gain", 3.0, duration=1.0, var="wind_gain"),
              Event(1, 0.5, "parameters", "wave", "set", 0.0, var="wave_on")]
    fs = FaultSet([], events)
    start = {"wind_gain": 2.0, "wave_on": 1.0}
    assert fs.parameter_vars == ["wind_gain", "wave_on"]
    changes = {k: fs.parameters(k * 0.25, start) for k in range(12)}
    assert changes == {0: {}, 1: {}, 2: {"wave_on": 0.0}, 3: {}, 4: {"wind_gain": 6.0},
                       5: {}, 6: {}, 7: {}, 8: {"wind_gain": 2.0}, 9: {}, 10: {}, 11: {}}


def test_parameter_ramp_updates_every_step_of_its_duration():
    fs = FaultSet([], [Event(0, 1.0, "parameters", "wind", "ramp", 1.0, duration=0.5,
                             var="wind_gain")])
    changes = [fs.parameters(k * 0.125, {"wind_gain": 0.0}) for k in range(16)]
    assert changes[:9] == [{}] * 9  # t = 1.0: the ramp starts at the start value
    assert [c["wind_gain"] for c in changes[9:12]] == [0.25, 0.5, 0.75]
    assert changes[12] == {"wind_gain": 1.0} and changes[13:] == [{}] * 3


# --- transitions -------------------------------------------------------------------------

def test_transitions_are_reported_once_each_in_time_order():
    fs = FaultSet([act("saturation", limits=(-1.0, 1.0), start=1.0, end=2.0),
                   sens("dropout", start=2.0, end=3.0, index=0)],
                  [Event(0, 0.5, "parameters", "wind", "ramp", 1.0, duration=1.0, var="w"),
                   Event(1, 4.0, "state", "x", "bias", 1.0)])
    seen = []
    for k in range(60):
        seen += [(round(tr.t, 6), tr.kind, tr.details["source"], tr.details["index"])
                 for tr in fs.transitions(k * 0.1)]
    assert seen == [(0.5, "fault_start", "events", 0),
                    (1.0, "fault_start", "actuator_faults", 0),
                    (1.5, "fault_end", "events", 0),
                    (2.0, "fault_end", "actuator_faults", 0),  # an end before a start
                    (2.0, "fault_start", "sensor_faults", 0),
                    (3.0, "fault_end", "sensor_faults", 0),
                    (4.0, "fault_start", "events", 1)]
    assert fs.transitions(100.0) == []


def test_transition_messages_and_details():
    fs = FaultSet([act("lag", "tau_u", 1, tau=0.2, start=0.0, end=1.0)],
                  [Event(2, 0.0, "parameters", "wind_gain", "ramp", 0.6, duration=5.0,
                         var="wind_gain")])
    start, ramp = fs.transitions(0.0)
    assert start.kind == "fault_start"
    assert start.message == "actuator_faults[1]: lag on tau_u starts"
    assert start.details == {"source": "actuator_faults", "index": 1, "signal": "tau_u",
                             "kind": "lag"}
    assert ramp.message == "events[2]: ramp 0.6 on parameters.wind_gain starts"
    end, ramp_end = fs.transitions(10.0)
    assert end.message == "actuator_faults[1]: lag on tau_u ends, back to nominal"
    assert ramp_end.t == 5.0 and "reached 0.6, holding" in ramp_end.message


def test_empty_set_passes_everything_through():
    fs = FaultSet()
    assert not fs
    assert fs.actuators(0.0, {"u": 1.0}, DT) == {"u": 1.0}
    assert fs.sensors(0.0, {"x": 2.0}) == {"x": 2.0}
    assert fs.parameters(0.0, {}) == {} and fs.transitions(1e9) == []


def test_unknown_kind_is_refused_at_construction():
    with pytest.raises(ValueError, match="sparkle"):
        FaultSet([act("sparkle")])


def test_parameters_need_every_start_value():
    fs = FaultSet([], [Event(0, 0.0, "parameters", "wind", "set", 1.0, var="wind_gain")])
    with pytest.raises(KeyError, match="wind_gain"):
        fs.parameters(0.0, {})
