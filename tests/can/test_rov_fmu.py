"""The ROV FMU: valid FMI 2.0/3.0, the two agree, libcosim agrees, and the right-hand side
(allocation, saturation, lag, Coriolis/damping, current) matches hand-computed values."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

STATES = ("x", "y", "z", "psi", "u", "v", "w", "r", *(f"thrust_{i}" for i in range(1, 7)))
INPUTS = tuple(f"thrust_cmd_{i}" for i in range(1, 7))
DRIVER = Path(__file__).parents[1] / "fmus" / "libcosim_driver.py"
STEP = 0.02


def theta(p: dict[str, float]) -> np.ndarray:
    """Eq. (6) with the signs of docs/rov_model.md, written independently of model.c."""
    c, s, cz = math.cos(p["chi"]), math.sin(p["chi"]), math.cos(p["zeta"])
    a = 0.5 * p["thr_b"] * s + 0.5 * p["thr_a"] * c
    return np.array([[c, c, c, c, 0, 0], [-s, s, s, -s, 0, 0], [0, 0, 0, 0, cz, cz],
                     [-a, a, -a, a, 0, 0]])


def masses(p: dict[str, float]) -> np.ndarray:
    return np.array([p["m"] - p["Xudot"], p["m"] - p["Yvdot"], p["m"] - p["Zwdot"],
                     p["Iz"] - p["Nrdot"]])


def commands(n: int, hold: int, seed: int) -> list[list[float]]:
    rng = np.random.default_rng(seed)
    levels = rng.uniform(-700.0, 700.0, size=(n // hold + 1, 6))  # partly beyond 500 N
    return [list(map(float, levels[k // hold])) for k in range(n)]


def run(plant, inputs: list[list[float]], h: float) -> np.ndarray:
    rows = []
    for row in inputs:
        plant.set(**dict(zip(INPUTS, row, strict=True)))
        plant.step(h)
        rows.append(plant.get(STATES))
    return np.array(rows)


@pytest.mark.parametrize("version", [2, 3])
def test_validates(rov_fmus: dict, version: int) -> None:
    assert validate_fmu(str(rov_fmus[version])) == []


def test_fmi2_and_fmi3_agree(make_rov) -> None:
    inputs = commands(150, hold=20, seed=1)
    out = []
    for version in (2, 3):
        plant = make_rov(version)
        plant.initialize(current_on=1.0, model_error=0.4)
        out.append(run(plant, inputs, STEP))
    np.testing.assert_array_equal(out[0], out[1])
    assert np.all(np.isfinite(out[0])) and np.ptp(out[0][:, 0]) > 0.01


def test_libcosim_matches_fmpy(tmp_path: Path, rov_fmus: dict, make_rov) -> None:
    pytest.importorskip("libcosimpy")
    inputs = commands(100, hold=15, seed=2)
    plant = make_rov(2)
    initial = {"current_on": 1.0, "model_error": 0.4}
    plant.initialize(**initial)
    expected = run(plant, inputs, STEP)
    cfg = {"fmu": str(rov_fmus[2]), "step_size": STEP, "out": str(tmp_path / "rows.json"),
           "initial": [[plant.vr[n], v] for n, v in initial.items()],
           "input_vrs": [plant.vr[n] for n in INPUTS],
           "output_vrs": [plant.vr[n] for n in STATES], "inputs": inputs}
    (tmp_path / "cfg.json").write_text(json.dumps(cfg))
    result = subprocess.run([sys.executable, str(DRIVER), str(tmp_path / "cfg.json")],
                            capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, f"libcosim driver failed:\n{result.stdout}\n{result.stderr}"
    actual = np.array(json.loads((tmp_path / "rows.json").read_text()))
    np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-9)


def test_allocation_and_kinetics_at_rest(make_rov, params: dict) -> None:
    """Zero velocity, psi = 0: tau = Theta T and v' = tau / ((1 + e) M)."""
    thrusts = [120.0, -80.0, 200.0, 40.0, 300.0, -150.0]
    plant = make_rov(2)
    e = 0.4
    plant.initialize(model_error=e, psi0=0.0,
                     **{f"thrust_{i}0": t for i, t in enumerate(thrusts, start=1)})
    tau = theta(params) @ np.array(thrusts)
    np.testing.assert_allclose(plant.get(["tau_u", "tau_v", "tau_w", "tau_r"]), tau, atol=1e-9)
    der = plant.get(["der_u", "der_v", "der_w", "der_r"])
    np.testing.assert_allclose(der, tau / ((1 + e) * masses(params)), rtol=1e-12)
    # Hand numbers: tau_u = cos 45 (120 - 80 + 200 + 40) = 197.990 N; m11 = 283.6 kg.
    assert tau[0] == pytest.approx(197.98989873, abs=1e-6)
    assert der[0] == pytest.approx(197.98989873 / (1.4 * 283.6), rel=1e-9)


def test_pinv_allocation_reproduces_tau(params: dict) -> None:
    """The closed-form Theta^+ of docs/rov_model.md is numpy's pseudo-inverse."""
    th = theta(params)
    c, s = math.cos(params["chi"]), math.sin(params["chi"])
    a = 0.5 * params["thr_b"] * s + 0.5 * params["thr_a"] * c
    tu, tv, tw, tr = 300.0, -120.0, 80.0, 50.0
    u = [tu / (4 * c) - tv / (4 * s) - tr / (4 * a), tu / (4 * c) + tv / (4 * s) + tr / (4 * a),
         tu / (4 * c) + tv / (4 * s) - tr / (4 * a), tu / (4 * c) - tv / (4 * s) + tr / (4 * a),
         tw / (2 * math.cos(params["zeta"])), tw / (2 * math.cos(params["zeta"]))]
    np.testing.assert_allclose(np.linalg.pinv(th) @ [tu, tv, tw, tr], u, atol=1e-9)
    np.testing.assert_allclose(th @ u, [tu, tv, tw, tr], atol=1e-9)


def test_saturation_and_lag(make_rov, params: dict) -> None:
    plant = make_rov(2)
    plant.initialize(thrust_10=100.0)
    plant.set(thrust_cmd_1=800.0, thrust_cmd_2=-900.0, thrust_cmd_3=250.0)
    sat = plant.get(["thrust_sat_1", "thrust_sat_2", "thrust_sat_3"])
    assert sat == [500.0, -500.0, 250.0]
    tau = params["thrust_tau"]
    der = plant.get(["der_thrust_1", "der_thrust_2", "der_thrust_3"])
    np.testing.assert_allclose(der, [(500 - 100) / tau, -500 / tau, 250 / tau], rtol=1e-12)
    # First-order step response: T(t) = c (1 - exp(-t / tau)) from 0 (RK4, h_int = 1 ms).
    for _ in range(10):
        plant.step(0.01)
    t3 = plant.get(["thrust_3"])[0]
    assert t3 == pytest.approx(250.0 * (1 - math.exp(-0.1 / tau)), rel=1e-6)


def test_coriolis_damping_and_current(make_rov, params: dict) -> None:
    u, v, w, r = 0.3, -0.2, 0.1, 0.05
    plant = make_rov(3)
    plant.initialize(u0=u, v0=v, w0=w, r0=r, psi0=0.5, current_on=1.0)
    m11, m22, m33, m44 = masses(params)
    du = 100.0  # 100 + 30 sin(0)
    expected = [
        u * math.cos(0.5) - v * math.sin(0.5), u * math.sin(0.5) + v * math.cos(0.5), w, r,
        (du + m22 * v * r - (params["Xu"] + params["Xuu"] * abs(u)) * u) / m11,
        (du - m11 * u * r - (params["Yv"] + params["Yvv"] * abs(v)) * v) / m22,
        -(params["Zw"] + params["Zww"] * abs(w)) * w / m33,
        (-(m22 - m11) * u * v - (params["Nr"] + params["Nrr"] * abs(r)) * r) / m44,
    ]
    der = plant.get([f"der_{n}" for n in ("x", "y", "z", "psi", "u", "v", "w", "r")])
    np.testing.assert_allclose(der, expected, rtol=1e-12)
    assert plant.get(["dist_u", "dist_v"]) == [100.0, 100.0]
    plant.step(0.5)
    assert plant.get(["dist_u"])[0] == pytest.approx(100 + 30 * math.sin(0.5), rel=1e-12)


def test_bad_parameter_is_refused(make_rov) -> None:
    from fmpy.fmi1 import FMICallException

    plant = make_rov(2)
    with pytest.raises(FMICallException):
        plant.initialize(thrust_tau=0.0)
