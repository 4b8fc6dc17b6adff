"""Numerics and FMI behaviour of the hovercraft FMUs, driven by fmpy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from tests.fmus.helpers import INPUTS, STATES, piecewise_inputs, run_inputs

DISTURBED = dict(wind_on=1.0, wave_on=1.0, uncertainty=0.1)
DERS = tuple(f"der_{s}" for s in STATES)


def test_fmi2_and_fmi3_identical(make_plant) -> None:
    inputs = piecewise_inputs(200, hold=20)
    rows = []
    for version in (2, 3):
        plant = make_plant(version)
        plant.initialize(**DISTURBED)
        rows.append(run_inputs(plant, inputs, 0.05))
    assert np.array_equal(np.array(rows[0]), np.array(rows[1]))
    assert np.abs(np.array(rows[0])).max() > 0.1  # the craft did move


@pytest.mark.parametrize("version", [2, 3])
def test_step_size_independence(make_plant, version: int) -> None:
    one, many, odd = make_plant(version), make_plant(version), make_plant(version)
    for plant in (one, many, odd):
        plant.initialize(**DISTURBED, u0=0.4, r0=0.2)
        plant.set(tau_u=1.0, tau_r=0.3)
    one.step(0.1)
    for _ in range(100):
        many.step(0.001)
    for _ in range(8):
        odd.step(0.0125)
    a, b, c = (np.array(p.get(STATES)) for p in (one, many, odd))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(c, a, rtol=0, atol=1e-9)
    assert odd.get(["time"])[0] == pytest.approx(0.1, abs=1e-12)


def reference_rhs(p: dict[str, float], t: float, x: list[float], tau: list[float]) -> list[float]:
    """docs/hovercraft_model.md, written out independently of model.c."""
    _, _, psi, u, v, r = x
    s = 1 + p["uncertainty"]
    tau_u = min(max(tau[0], -p["tau_u_max"]), p["tau_u_max"])
    tau_r = min(max(tau[1], -p["tau_r_max"]), p["tau_r_max"])
    delta_u = 0.15 * (p["z_wind"] / 20) ** p["a_wind"] * p["V_a"]
    w_p = 2 * math.pi * 0.0025 * p["V_a"]
    s_wind = delta_u**2 / (w_p * (1 + 1.5 * p["w_wind"] / w_p))
    q = 0.5 * p["rho_a"] * (2 * s_wind * math.cos(p["w_wind"] * t)) ** 2
    k_wind = p["wind_on"] * p["wind_gain"] * q
    a_u = k_wind * math.sin(p["w_wind"] * t) * p["S_PP"] / p["m"]
    a_v = k_wind * math.sin(p["w_wind"] * t) * p["S_HP"] / p["m"]
    a_r = k_wind * math.cos(p["w_wind"] * t) * p["S_PP"] * p["l_c"] / p["Jz"]
    w = p["w_wave_spec"]
    s_wave = p["A_wave"] * p["g"] ** 2 / w**5 * math.exp(-p["B_wave"] / w**4)
    f_u = (
        p["wave_on"]
        * p["wave_gain"]
        * p["rho_w"]
        * p["g"]
        * p["l_c"]
        * s_wave
        * math.sin(p["w_wave"] * t)
    )
    m, jz = p["m"] * s, p["Jz"] * s
    return [
        u * math.cos(psi) - v * math.sin(psi),
        u * math.sin(psi) + v * math.cos(psi),
        r,
        v * r + (-p["Xu"] * s * u - p["Xuu"] * s * abs(u) * u + tau_u + f_u) / m + a_u,
        -u * r + (-p["Yv"] * s * v - p["Yvv"] * s * abs(v) * v + p["wave_v_ratio"] * f_u) / m + a_v,
        (-p["Nr"] * s * r - p["Nrr"] * s * abs(r) * r + tau_r + p["wave_r_ratio"] * f_u) / jz + a_r,
    ]


@pytest.mark.parametrize("version", [2, 3])
def test_derivative_locals_match_equations(make_plant, version: int) -> None:
    import tomllib

    from fmus.build import plant_dir

    toml = tomllib.loads((plant_dir("hovercraft") / "params.toml").read_text())
    params = {k: e["value"] for k, e in toml["parameters"].items()} | DISTURBED
    rng = np.random.default_rng(7)
    for _ in range(5):
        x = [float(a) for a in rng.uniform(-2, 2, 6)]
        tau = [float(a) for a in rng.uniform(-3, 3, 2)]
        t0 = float(rng.uniform(0, 30))
        plant = make_plant(version)
        plant.initialize(
            t0, **DISTURBED, **{f"{s}0": val for s, val in zip(STATES, x, strict=True)}
        )
        plant.set(**dict(zip(INPUTS, tau, strict=True)))
        assert plant.get(STATES) == x
        expected = reference_rhs(params, t0, x, tau)
        np.testing.assert_allclose(plant.get(DERS), expected, rtol=1e-12, atol=1e-12)
        applied = plant.get(["tau_u_applied", "tau_r_applied"])
        assert applied == [float(np.clip(tau[0], -1.5, 1.5)), float(np.clip(tau[1], -2, 2))]


@pytest.mark.parametrize("version", [2, 3])
def test_step_before_init_is_an_error(make_plant, version: int) -> None:
    plant = make_plant(version)
    with pytest.raises(FMICallException) as info:
        plant.step(0.1)
    assert info.value.status == 3  # fmi2Error / fmi3Error


@pytest.mark.parametrize("version", [2, 3])
def test_bad_calls_after_init_are_errors(make_plant, version: int) -> None:
    plant = make_plant(version)
    plant.initialize()
    for call in (
        lambda: plant.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=-0.1),
        lambda: plant.set(m=3.0),  # fixed parameter after initialization
        lambda: plant.set(x=1.0),  # output
        lambda: plant.fmu.doStep(currentCommunicationPoint=5.0, communicationStepSize=0.1),
    ):
        with pytest.raises(FMICallException) as info:
            call()
        assert info.value.status == 3
    plant.set(wind_on=1.0, tau_u=1.0)  # tunable parameter and input are fine
    plant.step(0.1)
    assert plant.get(["u"])[0] > 0.0


def test_wrong_token_refused(unzipped: dict) -> None:
    from fmpy.fmi2 import FMU2Slave

    fmu = FMU2Slave(
        guid="{00000000-0000-0000-0000-000000000000}",
        unzipDirectory=unzipped[2],
        modelIdentifier="hovercraft",
    )
    with pytest.raises(Exception, match="instantiate"):
        fmu.instantiate()
