"""Reference trajectories: known values, continuity of the heading, the registry."""

import math

import numpy as np
import pytest

from controllers.common.references import reference


def test_lemniscate_known_values() -> None:
    ref = reference("case1", A=3.0, w=0.2)
    rows = ref.at(np.array([0.0, math.pi / 2 / 0.2]))
    # t = 0: origin, heading along the +x,+y diagonal
    np.testing.assert_allclose(rows[0], [0.0, 0.0, math.pi / 4], atol=1e-12)
    # quarter period: lobe tip (A, 0), moving in -y (sin = 1, cos = 0: x' = 0, y' = -A w)
    np.testing.assert_allclose(rows[1], [3.0, 0.0, -math.pi / 2], atol=1e-12)


def test_lemniscate_passes_origin_every_half_period() -> None:
    ref = reference("case1", A=3.0, w=0.2)
    t = np.arange(6) * math.pi / 0.2
    np.testing.assert_allclose(ref.at(t)[:, :2], 0.0, atol=1e-12)


def test_sinusoid_known_values() -> None:
    ref = reference("case2", a=0.5)
    rows = ref.at(np.array([0.0, math.pi / 2, math.pi]))
    np.testing.assert_allclose(rows[0], [0.0, 0.0, math.pi / 4], atol=1e-12)
    np.testing.assert_allclose(rows[1], [0.25 * math.pi, 0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(rows[2], [0.5 * math.pi, 0.0, -math.pi / 4], atol=1e-12)


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_velocity_is_derivative_of_position(name: str) -> None:
    ref = reference(name)
    t = np.linspace(0.0, 60.0, 6001)
    x, y = ref.position(t)
    dx, dy = ref.velocity(t)
    np.testing.assert_allclose(np.gradient(x, t)[1:-1], dx[1:-1], atol=1e-4)
    np.testing.assert_allclose(np.gradient(y, t)[1:-1], dy[1:-1], atol=1e-4)


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_heading_is_continuous_and_matches_atan2(name: str) -> None:
    ref = reference(name)
    t = np.linspace(-20.0, 200.0, 22001)
    psi = ref.at(t)[:, 2]
    assert np.max(np.abs(np.diff(psi))) < 0.05
    dx, dy = ref.velocity(t)
    np.testing.assert_allclose(np.cos(psi), dx / np.hypot(dx, dy), atol=1e-12)
    np.testing.assert_allclose(np.sin(psi), dy / np.hypot(dx, dy), atol=1e-12)


def test_lemniscate_heading_goes_past_pi_without_jump() -> None:
    # the left lobe is driven heading "west": psi_d leaves (-pi, pi] continuously
    psi = reference("case1").at(np.linspace(0.0, 2 * math.pi / 0.2, 5001))[:, 2]
    assert psi.min() < -math.pi
    assert np.max(np.abs(np.diff(psi))) < 0.05


def test_single_times_in_any_order_land_on_the_same_branch() -> None:
    grid = np.linspace(0.0, 120.0, 1201)
    expected = reference("case1").at(grid)[:, 2]
    fresh = reference("case1")
    order = np.random.default_rng(1).permutation(len(grid))
    got = np.empty(len(grid))
    for i in order:
        got[i] = fresh.at(np.array([grid[i]]))[0, 2]
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_heading_near_previous_value() -> None:
    ref = reference("case1")
    psi_a = ref.at(np.array([40.0]))[0, 2]
    assert ref.heading_near(40.0, psi_a + 2 * math.pi + 0.1) == pytest.approx(psi_a + 2 * math.pi)
    assert ref.heading_near(40.0, psi_a) == pytest.approx(psi_a)


def test_unknown_reference_lists_known_names() -> None:
    with pytest.raises(ValueError, match="case1, case2"):
        reference("figure8")


def test_bad_shape_parameter() -> None:
    with pytest.raises(ValueError):
        reference("case1", A=-1.0)
    with pytest.raises(TypeError):
        reference("case2", A=1.0)
