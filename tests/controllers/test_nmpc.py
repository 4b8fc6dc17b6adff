"""Hovercraft NMPC: settings validation, tracking in the offline loop, limits, RTI vs IPOPT.

Thresholds come from 100 s offline runs (nominal plant, RK4 at 1 ms, default settings):
measured position RMSE 0.61 m (Case 1) and 0.35 m (Case 2), 1.0 m / 0.66 m with uncertainty
0.1 and wind + waves on. The asserts allow 2x that. No timing is asserted here (see
benchmarks/bench_nmpc.py).
"""

import dataclasses
import math

import numpy as np
import pytest

from controllers.common.references import reference
from controllers.hovercraft.model import load_params
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from controllers.hovercraft.simulate import SimResult, closed_loop, simulate

U_MAX = np.array([1.5, 2.0])


@pytest.fixture(scope="module")
def params() -> dict[str, float]:
    return load_params()


def _assert_limits(res: SimResult, du_max: tuple[float, float]) -> None:
    u = res.u
    assert np.all(np.abs(u) <= U_MAX + 1e-9)
    du = np.diff(np.vstack([np.zeros(2), u]), axis=0)  # first move from u_{-1} = 0
    assert np.all(np.abs(du) <= np.array(du_max) + 1e-9)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("Np", 0),
        ("Np", 2.5),
        ("h", 0.0),
        ("Q", (10.0, -1.0, 2.0)),
        ("P", (1.0, 1.0, -1.0)),
        ("R", (-1.0, 1.0)),
        ("R_du", (1.0, -0.1)),
        ("du_max", (0.0, 0.5)),
        ("substeps", 0),
        ("solver", "acados"),
        ("qp_solver", "gurobi"),
        ("rti_iters", 0),
    ],
)
def test_settings_validation_names_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        NmpcSettings(**{field: value})


def test_settings_report_all_problems_and_are_frozen() -> None:
    with pytest.raises(ValueError) as err:
        NmpcSettings(Np=0, Q=(-1.0, 1.0, 1.0))
    assert "Np" in str(err.value) and "Q" in str(err.value)
    s = NmpcSettings()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.Np = 3  # type: ignore[misc]


@pytest.mark.parametrize(("case", "rmse_max"), [("case1", 1.2), ("case2", 0.7)])
def test_tracks_reference_nominal(case: str, rmse_max: float) -> None:
    res = simulate(case, duration=100.0)
    assert res.pos_rmse < rmse_max
    assert res.mse["psi"] < 0.02
    assert all(s == "success" for s in res.status)
    _assert_limits(res, NmpcSettings().du_max)


def test_tracks_with_uncertainty_and_disturbances() -> None:
    res = simulate(
        "case1", duration=100.0, plant_overrides={"uncertainty": 0.1, "wind_on": 1, "wave_on": 1}
    )
    assert res.pos_rmse < 2.0
    _assert_limits(res, NmpcSettings().du_max)


def test_limits_hold_when_they_bind(params: dict[str, float]) -> None:
    # aggressive weights from a far-off start: input and rate limits are both active
    s = NmpcSettings(Q=(1000.0, 1000.0, 10.0), R=(0.01, 0.01), R_du=(0.001, 0.001))
    ref = reference("case1")
    res = closed_loop(
        HovercraftNMPC(s, params, ref), ref, 10.0, params, x0=np.array([2.0, -1.0, 3.0, 0, 0, 0])
    )
    du = np.diff(np.vstack([np.zeros(2), res.u]), axis=0)
    assert np.any(np.abs(res.u[:, 0]) > 1.5 - 1e-6)  # the thrust limit was reached
    assert np.any(np.abs(du) > 0.5 - 1e-6)  # and so was a rate limit
    _assert_limits(res, s.du_max)


def test_rti_agrees_with_ipopt_on_converged_problem(params: dict[str, float]) -> None:
    ref = reference("case1")
    x = np.array([0.3, 0.2, 0.5, 0.2, 0.05, 0.1])
    u_prev = np.array([0.3, 0.1])
    rti = HovercraftNMPC(NmpcSettings(rti_iters=20), params, ref)
    ipopt = HovercraftNMPC(NmpcSettings(solver="ipopt"), params, ref)
    u_r, info_r = rti.make_step(2.0, x, u_prev=u_prev)
    u_i, info_i = ipopt.make_step(2.0, x, u_prev=u_prev)
    np.testing.assert_allclose(u_r, u_i, atol=1e-4)
    assert info_r["cost"] == pytest.approx(info_i["cost"], rel=1e-5)
    assert info_i["status"] == "Solve_Succeeded"
    # a single real-time iteration from a cold start is already close
    one = HovercraftNMPC(NmpcSettings(), params, ref)
    u_1, _ = one.make_step(2.0, x, u_prev=u_prev)
    np.testing.assert_allclose(u_1, u_i, atol=0.05)


def test_info_fields(params: dict[str, float]) -> None:
    ctrl = HovercraftNMPC(NmpcSettings(), params, reference("case2"))
    u, info = ctrl.make_step(0.0, np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0]))
    assert u.shape == (2,)
    assert set(info) == {"solve_ms", "solve_cpu_ms", "status", "iters", "cost"}
    assert 0.0 <= info["solve_cpu_ms"]
    assert info["status"] == "success" and info["iters"] >= 1 and info["cost"] > 0.0
    assert ctrl.prediction is not None and ctrl.prediction.shape == (9, 6)
    with pytest.raises(ValueError, match="shape"):
        ctrl.make_step(0.1, np.zeros(5))


def test_wrapped_heading_measurement_gives_same_moves(params: dict[str, float]) -> None:
    # Case 1 drives the left lobe heading "west" (psi < -pi); feed one controller the
    # continuous psi and another the same angle wrapped to (-pi, pi]: no 2 pi spin.
    ref = reference("case1")
    res = closed_loop(HovercraftNMPC(NmpcSettings(), params, ref), ref, 30.0, params)
    assert res.x[:, 2].min() < -math.pi
    a = HovercraftNMPC(NmpcSettings(), params, ref)
    b = HovercraftNMPC(NmpcSettings(), params, ref)
    for k in range(len(res.u)):
        x = res.x[k]
        xw = x.copy()
        xw[2] = math.atan2(math.sin(x[2]), math.cos(x[2]))
        ua, _ = a.make_step(float(res.t[k]), x)
        ub, _ = b.make_step(float(res.t[k]), xw)
        np.testing.assert_allclose(ua, ub, atol=1e-9)


def test_heading_offset_by_full_turns_is_not_chased(params: dict[str, float]) -> None:
    # a craft whose (unwrapped) heading is 2 pi away from the reference's branch must get
    # the same moves as one on the reference's branch
    ref = reference("case2")
    x = np.array([0.0, 0.5, 0.2, 0.1, 0.0, 0.0])
    x_turned = x.copy()
    x_turned[2] += 4 * math.pi
    ua, _ = HovercraftNMPC(NmpcSettings(), params, ref).make_step(0.0, x)
    ub, _ = HovercraftNMPC(NmpcSettings(), params, ref).make_step(0.0, x_turned)
    np.testing.assert_allclose(ua, ub, atol=1e-9)
