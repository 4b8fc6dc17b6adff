"""The helicopter FMU: validation and hand-computed physics (hover trim, flapping lag)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from fmus.build import ensure_fmu


@pytest.fixture(scope="module")
def fmus2() -> dict[int, Path]:
    return {v: ensure_fmu("helicopter", v) for v in (2, 3)}


@pytest.mark.parametrize("version", [2, 3])
def test_fmu_validates(fmus2: dict[int, Path], version: int) -> None:
    assert validate_fmu(str(fmus2[version])) == []


@pytest.mark.parametrize("version", [2, 3])
def test_hover_trim_is_an_equilibrium(fmus2: dict[int, Path], version: int) -> None:
    """T = -g at d_col = 0 balances gravity: level, still, zero inputs stay put (Eq. 1b, 3)."""
    r = simulate_fmu(str(fmus2[version]), stop_time=2.0, output_interval=0.5,
                     output=["x", "y", "z", "phi", "theta", "w"])
    last = r[-1]
    assert last["z"] == pytest.approx(-1.0, abs=1e-12)
    for k in ("x", "y", "phi", "theta", "w"):
        assert abs(last[k]) < 1e-12


def test_collective_gives_z_col_acceleration(fmus2: dict[int, Path]) -> None:
    """w' = Z_w w + Z_col d_col: with the servo settled, w after 0.2 s matches the first-order
    solution Z_col d (1 - e^(Z_w t)) / -Z_w within the servo's 10 ms lag."""
    d = 0.05
    r = simulate_fmu(str(fmus2[2]), stop_time=0.3, output_interval=0.01,
                     start_values={"d_col": d, "servo_rate": 1e3, "servo_tau": 1e-3},
                     output=["w"])
    zw, zc = -0.614, -45.8
    t = 0.3
    expect = zc * d * (1.0 - math.exp(zw * t)) / -zw
    assert r["w"][-1] == pytest.approx(expect, rel=0.02)


def test_flapping_time_constant(fmus2: dict[int, Path]) -> None:
    """With the flap moments off (L_b = M_a = 0: no body rates), a lateral-cyclic step gives
    b(t) = B_lat d (1 - e^(-t / tau_f)): at t = tau_f 63.2 % of B_lat d."""
    d, b_lat, tau = 0.5, 0.14, 0.05
    r = simulate_fmu(str(fmus2[2]), stop_time=0.3, output_interval=tau / 10,
                     start_values={"d_lat": d, "L_b": 0.0, "M_a": 0.0, "servo_rate": 1e4,
                                   "servo_tau": 1e-4, "h_int": 1e-5},
                     output=["b", "p"])
    i = int(round(10))  # t = tau
    assert r["time"][i] == pytest.approx(tau)
    assert r["b"][i] == pytest.approx(b_lat * d * (1.0 - math.exp(-1.0)), rel=0.01)
    assert r["b"][-1] == pytest.approx(b_lat * d, rel=0.01)
    assert abs(r["p"]).max() == 0.0


def test_wind_gives_the_paper_disturbance(fmus2: dict[int, Path]) -> None:
    """At rest in a 5 m/s north wind, d_x = X_u (0 - 5) (paper Sec. 6: d_x = X_u du)."""
    r = simulate_fmu(str(fmus2[2]), stop_time=0.01, output_interval=0.01,
                     start_values={"wind_n": 5.0}, output=["dist_x", "dist_y", "wind_vn"])
    assert r["dist_x"][0] == pytest.approx(-0.0505 * -5.0)
    assert r["wind_vn"][0] == 5.0 and r["dist_y"][0] == 0.0
