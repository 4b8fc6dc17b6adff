"""The plant FMU and the controller's CasADi nominal model: same equations, same numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controllers.hovercraft.model import load_params, nominal_rhs
from fmus.build import ensure_fmu
from hil.binding import load_binding
from hil.fmu.plant import FmuPlant

BINDING = Path(__file__).parents[2] / "fmus" / "hovercraft" / "binding.toml"
STATE = ("x", "y", "psi", "u", "v", "r")


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_rhs_equals_casadi_nominal_model(version):
    params = load_params()
    f = nominal_rhs(params)
    rng = np.random.default_rng(20261213)
    binding = load_binding(BINDING)
    worst = 0.0
    for _ in range(25):
        x = rng.uniform([-5, -5, -np.pi, -1.5, -1.0, -2.0], [5, 5, np.pi, 1.5, 1.0, 2.0])
        u = rng.uniform([-params["tau_u_max"], -params["tau_r_max"]],
                        [params["tau_u_max"], params["tau_r_max"]])
        start = {f"{k}0": float(v) for k, v in zip(STATE, x, strict=True)}
        start |= {"tau_u": float(u[0]), "tau_r": float(u[1]), "uncertainty": 0.0,
                  "wind_on": 0.0, "wave_on": 0.0}
        with FmuPlant(ensure_fmu("hovercraft", version), binding) as plant:
            plant.setup(start)
            fmu_dx = np.array(plant.get_values([f"der_{k}" for k in STATE]))
        casadi_dx = np.array(f(x, u)).ravel()
        np.testing.assert_allclose(fmu_dx, casadi_dx, rtol=1e-12, atol=1e-12)
        worst = max(worst, float(np.max(np.abs(fmu_dx - casadi_dx))))
    assert worst < 1e-12


def test_uncertainty_changes_the_plant_not_the_model():
    """With uncertainty the FMU departs from the nominal model, so the test above can fail."""
    params = load_params()
    f = nominal_rhs(params)
    x = np.array([0.0, 0.0, 0.3, 0.8, 0.2, 0.5])
    u = np.array([1.0, 0.5])
    start = {f"{k}0": float(v) for k, v in zip(STATE, x, strict=True)}
    start |= {"tau_u": 1.0, "tau_r": 0.5, "uncertainty": 0.2}
    with FmuPlant(ensure_fmu("hovercraft", 2), load_binding(BINDING)) as plant:
        plant.setup(start)
        fmu_dx = np.array(plant.get_values([f"der_{k}" for k in STATE]))
    nominal = np.array(f(x, u)).ravel()
    assert np.allclose(fmu_dx[:3], nominal[:3])  # kinematics do not depend on it
    # M, C and D scale together, so uncertainty acts where the inputs enter (surge, yaw)
    assert abs(fmu_dx[3] - nominal[3]) > 1e-3 and abs(fmu_dx[5] - nominal[5]) > 1e-3
