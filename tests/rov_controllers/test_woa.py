"""WOA finds a known minimum (seeded) and improves the depth ISE; the gains file loads."""

import numpy as np
import pytest

from controllers.rov.depth_pid import DepthPidSettings
from controllers.rov.model import load_params
from controllers.rov.woa import GAIN_BOUNDS, depth_ise, main, woa_minimize


def test_woa_finds_sphere_minimum_and_is_seeded() -> None:
    f = lambda p: np.sum((p - np.array([1.5, -2.0, 0.5])) ** 2, axis=1)  # noqa: E731
    bounds = np.array([[-5.0, 5.0]] * 3)
    best, val, hist = woa_minimize(f, bounds, n_whales=20, iterations=60, seed=3)
    np.testing.assert_allclose(best, [1.5, -2.0, 0.5], atol=1e-2)
    assert val < 1e-4 and all(b <= a for a, b in zip(hist, hist[1:], strict=False))
    again, _, _ = woa_minimize(f, bounds, n_whales=20, iterations=60, seed=3)
    np.testing.assert_array_equal(best, again)


def test_woa_improves_depth_ise_over_initial_gains(tmp_path) -> None:
    params = load_params()
    initial = np.array([[200.0, 0.0, 200.0]])
    ise0 = float(depth_ise(initial, params)[0])
    best, val, _ = woa_minimize(lambda g: depth_ise(g, params, duration=10.0),
                                np.array(GAIN_BOUNDS), n_whales=8, iterations=6, seed=1)
    assert float(depth_ise(best[None], params)[0]) < ise0
    out = tmp_path / "gains.toml"
    assert main(["--out", str(out), "--seed", "2", "--iterations", "2", "--whales", "4"]) == 0
    s = DepthPidSettings.from_file(out)
    assert s.Kp >= 0.0 and s.Ki >= 0.0 and s.Kd >= 0.0


def test_default_gains_file_loads() -> None:
    s = DepthPidSettings.from_file()
    assert s.Kp > 0.0 and s.Kd > 0.0


@pytest.mark.parametrize(("field", "value"), [("Kp", -1.0), ("dt", 0.0)])
def test_pid_settings_validation_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=rf"\b{field}\b"):
        DepthPidSettings(**{field: value})
