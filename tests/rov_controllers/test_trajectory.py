"""Bezier QP constraints on the paper's trajectory test, corridor geometry, settings errors."""

import math

import numpy as np
import pytest

from controllers.rov.bezier import BezierSettings
from controllers.rov.corridor import CorridorSettings, DockingCorridor
from controllers.rov.simulate import PAPER_START_TRAJECTORY
from controllers.rov.trajectory import DockingPlanner, RecedingTrajectory, TrajectorySettings

TOL = 1e-7


@pytest.fixture(scope="module")
def plan():
    """Paper Sec. 5.1: from [-10, 4, 2, pi/3] at rest to the station at rest in 40 s, with a
    junction waypoint (the paper's 'midpoint') fixed at x = -5 m."""
    planner = DockingPlanner()
    start = np.zeros((4, 4))
    start[:, 0] = PAPER_START_TRAJECTORY
    wp = np.full((planner.bezier_settings.n_segments - 1, 4), np.nan)
    wp[1, 0] = -5.0
    p = planner.plan(0.0, 40.0, start, waypoints=wp)
    assert p is not None and not p.corridor_relaxed
    return p, wp


def test_waypoints_and_rest_at_both_ends(plan) -> None:
    p, wp = plan
    c = p.curve
    np.testing.assert_allclose(c.evaluate(0.0)[0], PAPER_START_TRAJECTORY, atol=TOL)
    np.testing.assert_allclose(c.evaluate(40.0)[0], [0, 0, 0, 0], atol=TOL)
    for lv in (1, 2, 3):
        np.testing.assert_allclose(c.evaluate([0.0, 40.0], lv), 0.0, atol=TOL)
    assert c.evaluate(c.breaks[2])[0, 0] == pytest.approx(wp[1, 0], abs=TOL)


def test_continuity_up_to_jerk(plan) -> None:
    c = plan[0].curve
    for tb in c.breaks[1:-1]:
        for lv in range(4):
            left, right = c.evaluate(tb - 1e-9, lv)[0], c.evaluate(tb + 1e-9, lv)[0]
            np.testing.assert_allclose(left, right, atol=1e-6)


def test_velocity_acceleration_bounds(plan) -> None:
    c = plan[0].curve
    s = BezierSettings()
    ts = np.linspace(0.0, 40.0, 8001)
    assert np.max(np.abs(c.evaluate(ts, 1))) <= s.v_max + TOL
    assert np.max(np.abs(c.evaluate(ts, 2))) <= s.a_max + TOL
    # the hodograph control points bound them too (what the QP constrains)
    assert np.max(np.abs(c.hodograph(1))) <= s.v_max + TOL
    assert np.max(np.abs(c.hodograph(2))) <= s.a_max + TOL


def test_control_points_and_curve_in_corridor(plan) -> None:
    p, _ = plan
    c = p.curve
    for ax in range(4):
        assert np.all(c.ctrl[ax] >= p.boxes[:, ax, :1] - TOL)
        assert np.all(c.ctrl[ax] <= p.boxes[:, ax, 1:] + TOL)
    corr = DockingCorridor()
    for t in np.linspace(0.0, 40.0, 801):
        assert corr.contains(c.evaluate(t)[0][:3], tol=1e-6)
    # the boxes shrink towards the station (Fig. 5)
    widths = p.boxes[:, 1, 1] - p.boxes[:, 1, 0]
    assert np.all(np.diff(widths) <= 1e-12) and widths[0] > widths[-1]


def test_corridor_geometry() -> None:
    corr = DockingCorridor(CorridorSettings(light_spacing_h=0.4, light_spacing_v=0.3))
    hy, hz = corr.view_half_widths(10.0)
    assert hy == pytest.approx(math.tan(math.radians(40.0)) * 10.0 - 0.2)
    assert hz == pytest.approx(math.tan(math.radians(40.0)) * 10.0 - 0.15)
    hy0, hz0 = corr.view_half_widths(0.0)
    assert hy0 == hz0 == CorridorSettings().min_half_width
    assert corr.contains(np.array([-10.0, 4.0, 2.0]))
    assert not corr.contains(np.array([-1.0, 2.0, 0.0]))  # outside the view cone
    assert not corr.contains(np.array([2.0, 0.0, 0.0]))  # behind the station: not free
    b = corr.boxes(np.array([[-10.0, -6.0], [-6.0, -2.0]]), (1.0, 0.0))
    assert b[0, 1, 1] == pytest.approx(min(6.0, math.tan(math.radians(40)) * 6.0 - 0.2))
    assert b[1, 1, 1] == pytest.approx(math.tan(math.radians(40)) * 2.0 - 0.2)
    assert b[0, 3, 0] == pytest.approx(-0.3) and b[0, 3, 1] == pytest.approx(1.3)


def test_receding_replans_on_the_grid_and_stays_bounded() -> None:
    tr = RecedingTrajectory(TrajectorySettings(t_dock=40.0))
    tr.start(0.0, np.array(PAPER_START_TRAJECTORY))
    n0 = tr.n_replans
    for k in range(1, 400):  # 4 s at delta: re-plan every 25 samples
        t = k * 0.01
        tr.update(t, tr.sample(t)[0][0] + 1e-3)
    assert tr.n_replans - n0 == 15 and tr.n_failed == 0
    ts = np.linspace(4.0, 40.0, 500)
    assert np.max(np.abs(tr.sample(ts)[1])) <= 0.5 + 1e-6


@pytest.mark.parametrize(
    ("cls", "field", "value"),
    [
        (BezierSettings, "order", 5),
        (BezierSettings, "v_max", 0.0),
        (BezierSettings, "qp_solver", "gurobi"),
        (CorridorSettings, "alpha_deg", 200.0),
        (CorridorSettings, "free_box", ((0.0, -1.0), (0, 1), (0, 1))),
        (TrajectorySettings, "M", 0),
        (TrajectorySettings, "start_from", "guess"),
    ],
)
def test_settings_validation_names_the_field(cls, field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        cls(**{field: value})


def _evaluate_reference(curve, t, level: int) -> np.ndarray:
    """The per-level evaluation as it was before `evaluate_levels` (one basis per call)."""
    tt = np.atleast_1d(np.asarray(t, dtype=float))
    tc = np.clip(tt, curve.breaks[0], curve.breaks[-1])
    j = np.clip(np.searchsorted(curve.breaks, tc, side="right") - 1, 0, len(curve.durations) - 1)
    tau = (tc - curve.breaks[j]) / curve.durations[j]
    pts = curve.hodograph(level)
    d = pts.shape[2] - 1
    basis = np.array([math.comb(d, i) * tau**i * (1.0 - tau) ** (d - i) for i in range(d + 1)])
    out = np.einsum("atk,kt->ta", pts[:, j, :], basis)
    if level > 0:
        out[(tt < curve.breaks[0]) | (tt > curve.breaks[-1])] = 0.0
    return out


def test_evaluate_levels_is_bit_identical_to_one_level_at_a_time(plan) -> None:
    """The shared powers of tau must not change a bit: the lockstep logs depend on it."""
    curve = plan[0].curve
    rng = np.random.default_rng(15)
    times = [rng.uniform(curve.t0 - 2.0, curve.t_end + 2.0, size=n) for n in (1, 7, 40)]
    times += [float(curve.t0), float(curve.t_end), float(curve.breaks[2]), curve.t_end + 1.0]
    for t in times:
        got = curve.evaluate_levels(t)
        for level in range(4):
            want = _evaluate_reference(curve, t, level)
            assert got[level].tobytes() == want.tobytes()
            assert curve.evaluate(t, level).tobytes() == want.tobytes()


def test_bezier_qp_reuses_its_matrices_without_changing_a_solution() -> None:
    """A plan's four axes share the durations, so H and A are made once: the same call
    sequence with the matrices made afresh for every solve gives the same bits (qpOASES
    keeps state between calls, so both QPs see the same history)."""
    from controllers.rov.bezier import BezierQP

    settings = BezierSettings()
    start = np.array([-8.0, 0.0, 0.0, 0.0])
    end = np.array([0.0, 0.0, 0.0, 0.0])
    cached, afresh = BezierQP(settings), BezierQP(settings)
    for d in (8.0, 8.0, 9.0, 9.0, 8.0):
        afresh._last_matrices = None  # what every solve did before the reuse
        a, ok_a = afresh.solve(np.full(5, d), start, end)
        c, ok_c = cached.solve(np.full(5, d), start, end)
        assert ok_a and ok_c and c.tobytes() == a.tobytes()
    assert cached._last_matrices is not None
