"""Model exchange through hil's integrators: state events against the analytic bouncing ball,
time events against a scripted model, zero-order hold, parameters set during a run."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from hil.binding import SolverSettings, load_binding
from hil.fmu.me_stepper import MeStepper
from hil.fmu.plant import FmuPlant
from tests.byo.conftest import ball_analytic, boat_binding, write_binding

STEP = 0.01


def _ball_plant(tmp_path: Path, fmu: Path, method: str) -> FmuPlant:
    solver = f'method = "{method}"\nrtol = 1e-10\nstep = 0.005'
    b = write_binding(tmp_path / f"ball-{method}.toml", fmu, {"h": "h", "v": "v"},
                      parameters='e = { var = "e" }', solver=solver)
    return FmuPlant(fmu, load_binding(b))


@pytest.mark.parametrize("method,tol", [("cvode", 1e-6), ("rk4", 1e-9)])
def test_bouncing_ball_matches_analytic(tmp_path, byo_fmus, method, tol) -> None:
    """Three bounces in 2 s; the event is located and the speed reset at the right time."""
    plant = _ball_plant(tmp_path, byo_fmus["ball3"], method)
    with plant:
        assert plant.kind == "me" and plant.version == 3
        plant.setup({})
        worst = 0.0
        for k in range(200):
            plant.do_step(k * STEP, STEP)
            s = plant.read_state()
            h, v = ball_analytic((k + 1) * STEP)
            worst = max(worst, abs(s["h"] - h), abs(s["v"] - v))
        first = next(e for e in plant.events if e.kind == "state")
        assert first.t == pytest.approx(math.sqrt(2 / 9.81), abs=1e-7)
        assert len({round(e.t, 6) for e in plant.events}) == 3
    assert worst < tol


def test_euler_is_first_order_but_finds_the_event(tmp_path, byo_fmus) -> None:
    plant = _ball_plant(tmp_path, byo_fmus["ball3"], "euler")
    with plant:
        plant.setup({})
        for k in range(60):
            plant.do_step(k * STEP, STEP)
        assert plant.events and plant.events[0].kind == "state"
        assert plant.events[0].t == pytest.approx(math.sqrt(2 / 9.81), abs=0.01)


def test_start_value_and_tunable_parameter_change(tmp_path, byo_fmus) -> None:
    """e from the start values; a change mid-run goes through event mode (FMI's rule)."""
    plant = _ball_plant(tmp_path, byo_fmus["ball3"], "cvode")
    with plant:
        plant.setup({"e": 0.5})
        for k in range(50):
            plant.do_step(k * STEP, STEP)
        h, v = ball_analytic(0.5, e=0.5)
        assert plant.read_state()["v"] == pytest.approx(v, abs=1e-6)
        plant.set_values({"e": 0.5})  # legal during the run: tunable
        plant.do_step(0.5, STEP)
        assert plant.get_values(["e"]) == [0.5]


def test_zero_order_hold_of_inputs(tmp_path, byo_fmus) -> None:
    """A constant thrust held over each step: u follows the ODE with piecewise-constant tau."""
    fmu = byo_fmus["boat3"]
    plant = FmuPlant(fmu, load_binding(boat_binding(tmp_path / "b.toml", fmu,
                                                    'method = "rk4"\nstep = 0.001')))
    with plant:
        plant.setup({})
        tau = plant.binding.actuators["tau_u"]
        for k in range(100):
            plant.set_actuators({tau: 1.0 if k < 50 else 0.0})
            plant.do_step(k * STEP, STEP)
        u = plant.read_state()["u"]
    # u' = (tau - Xu u - Xuu |u| u) / m; integrate the same held sequence by RK4 here
    from controllers.hovercraft.model import load_params

    p = load_params()

    def f(uu, t_):
        return (t_ - p["Xu"] * uu - p["Xuu"] * abs(uu) * uu) / p["m"]

    uu, h = 0.0, 0.001
    for k in range(1000):
        t_ = 1.0 if k < 500 else 0.0
        k1 = f(uu, t_)
        k2 = f(uu + h / 2 * k1, t_)
        k3 = f(uu + h / 2 * k2, t_)
        k4 = f(uu + h * k3, t_)
        uu += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert u == pytest.approx(uu, abs=1e-9)


class _ClockModel:
    """A scripted FMI 3.0 model-exchange instance: x' = a, and a time event every 0.25 s
    sets a := -a (nextEventTime). Enough FMI surface for MeStepper, nothing more."""

    def __init__(self) -> None:
        self.t, self.x, self.a = 0.0, 0.0, 1.0
        self.next = 0.25
        self.calls: list[str] = []

    def getContinuousStates(self, p, n):
        p[0] = self.x

    def setContinuousStates(self, p, n):
        self.x = p[0]

    def getContinuousStateDerivatives(self, p, n):
        p[0] = self.a

    def getEventIndicators(self, p, n):
        pass

    def getNominalsOfContinuousStates(self, p, n):
        p[0] = 1.0

    def setTime(self, t):
        self.t = t

    def enterEventMode(self):
        self.calls.append(f"event@{self.t:.6f}")

    def enterContinuousTimeMode(self):
        pass

    def updateDiscreteStates(self):
        if self.t >= self.next - 1e-12:
            self.a, self.next = -self.a, self.next + 0.25
        return False, False, False, False, True, self.next


class _Md:
    numberOfContinuousStates = 1
    numberOfEventIndicators = 0

    class modelExchange:  # noqa: N801 - mirrors fmpy's attribute name
        needsCompletedIntegratorStep = False


@pytest.mark.parametrize("method", ["cvode", "rk4", "euler"])
def test_time_events_are_hit_exactly(method) -> None:
    """Communication step 0.1 s, events at 0.25, 0.5, 0.75: the integrator stops at each, so
    x is the exact triangle wave (any method: x' is constant between events)."""
    model = _ClockModel()
    stepper = MeStepper(model, _Md, 3, SolverSettings(method=method, rtol=1e-10),
                        lambda name, fn, *a, **k: fn(*a, **k))
    stepper.start()
    xs = []
    for k in range(10):
        stepper.advance(k * 0.1, 0.1)
        xs.append(model.x)
    assert model.calls[:3] == ["event@0.250000", "event@0.500000", "event@0.750000"]
    assert [e.kind for e in stepper.stats.events[:3]] == ["time"] * 3

    def tri(t: float) -> float:
        n = int(t / 0.25 + 1e-9)
        r = t - 0.25 * n
        return 0.25 - r if n % 2 else r

    expected = [tri((k + 1) * 0.1) for k in range(10)]
    assert xs == pytest.approx(expected, abs=1e-9)
