"""The tricopter FMU: valid FMI 2.0/3.0 that agree, and its physics against hand numbers
(hover thrust = m g, a payload drop, Cheeseman-Bennett ground effect, the autopilot's
hover, seeded noise)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from controllers.tricopter.model import side_force_ratio

DERS = ["der_u", "der_v", "der_w"]


def hover_omega(p: dict, mass: float) -> float:
    """Rotor speed at which three level, untilted rotors carry m g: 3 Kf Omega^2 = m g."""
    return math.sqrt(mass * p["g"] / (3.0 * p["Kf"]))


def at_rest(make_tri, omega: float, **params: float):
    plant = make_tri(2)
    plant.initialize(noise_on=0.0, om10=omega, om20=omega, om30=omega, mu0=0.0, **params)
    return plant


@pytest.mark.parametrize("version", [2, 3])
def test_validates(tri_fmus: dict, version: int) -> None:
    assert validate_fmu(str(tri_fmus[version])) == []


def test_fmi2_and_fmi3_agree(make_tri) -> None:
    out = []
    for version in (2, 3):
        plant = make_tri(version)
        plant.initialize(noise_seed=7.0)
        rows = []
        for k in range(100):
            plant.set(phi_sp=0.1 * math.sin(0.05 * k), theta_sp=-0.05, psi_sp=0.2,
                      thrust_sp=0.4)
            plant.step(0.01)
            rows.append(plant.get(["x", "y", "z", "phi", "theta", "psi", "x_m", "om3", "mu"]))
        out.append(np.array(rows))
    np.testing.assert_array_equal(out[0], out[1])
    assert np.all(np.isfinite(out[0])) and np.ptp(out[0][:, 3]) > 0.01


def test_hover_thrust_is_m_g(make_tri, tri_params: dict) -> None:
    """Take-off mass 1.442 + 0.457 kg: at Omega_h = sqrt(m g / 3 Kf) = 406.4 rad/s the body
    neither climbs nor sinks (w' = 0) and the thrust is m g = 18.629 N."""
    p = tri_params
    m = p["m_empty"] + p["payload"]
    om = hover_omega(p, m)
    assert om == pytest.approx(406.39, abs=0.01)
    plant = at_rest(make_tri, om)
    assert plant.get(["thrust_n", "mass"]) == pytest.approx([m * p["g"], m], rel=1e-12)
    assert plant.get(DERS) == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)


def test_payload_drop_changes_the_hover_thrust(make_tri, tri_params: dict) -> None:
    """After dropping all 457 g the same rotor speeds accelerate the body up by
    g (m_full / m_empty - 1) = 3.109 m/s^2, and hover needs sqrt(m_empty / m_full) of the
    speed."""
    p = tri_params
    m_full, m_empty = p["m_empty"] + p["payload"], p["m_empty"]
    plant = at_rest(make_tri, hover_omega(p, m_full), payload=0.0)
    assert plant.get(["der_w"])[0] == pytest.approx(-p["g"] * (m_full / m_empty - 1.0),
                                                    rel=1e-9)
    assert plant.get(["der_w"])[0] == pytest.approx(-3.1090, abs=1e-3)
    plant2 = at_rest(make_tri, hover_omega(p, m_empty), payload=0.0)
    assert plant2.get(["der_w"])[0] == pytest.approx(0.0, abs=1e-9)


def test_ground_effect_raises_thrust_near_the_ground(make_tri, tri_params: dict) -> None:
    """Cheeseman-Bennett: rotor 0.10 + 0.05 m above ground, R = 0.127 m, z/R = 1.181:
    T_IGE / T_OGE = 1 / (1 - (R / 4 z)^2) = 1.0470; far up (1.5 m) it is 1.0004; the gain
    is held at z/R = 0.5 (4/3) on the ground."""
    p = tri_params
    om = hover_omega(p, p["m_empty"] + p["payload"])
    near = at_rest(make_tri, om, ground_effect_on=1.0, z0=-0.10)
    far = at_rest(make_tri, om, ground_effect_on=1.0, z0=-1.5)
    ground = at_rest(make_tri, om, ground_effect_on=1.0, z0=0.0)
    gain = near.get(["ge_gain"])[0]
    assert gain == pytest.approx(1.0 / (1.0 - (0.127 / (4 * 0.15)) ** 2), rel=1e-12)
    assert gain == pytest.approx(1.0470, abs=1e-4)
    assert far.get(["ge_gain"])[0] == pytest.approx(1.0004, abs=1e-4)
    assert ground.get(["ge_gain"])[0] == pytest.approx(4.0 / 3.0, rel=1e-12)
    assert near.get(["der_w"])[0] == pytest.approx(-p["g"] * (gain - 1.0), rel=1e-9)


def test_autopilot_holds_the_trim_hover(make_tri, tri_params: dict) -> None:
    """The inner P-PID and mixer hold a commanded roll and the tilt that cancels the drag
    moments: the side force ratio c = (Kt/Kf) l3 / (l1 (l1 + l3)) = 0.0587 needs roll
    -atan(c) = -3.36 deg and the tilt atan(Kt / (Kf l1)) = 13.5 deg; w stays near 0."""
    p = tri_params
    c = side_force_ratio(p)
    assert c == pytest.approx(0.05866, abs=1e-4)
    m = p["m_empty"] + p["payload"]
    plant = make_tri(2)
    plant.initialize(noise_on=0.0)
    thrust = m * p["g"] / math.sqrt(1.0 + c * c)
    for _ in range(300):
        plant.set(phi_sp=-math.atan(c), theta_sp=0.0, psi_sp=0.0,
                  thrust_sp=thrust / p["thrust_max"])
        plant.step(0.01)
    phi, theta, w, mu, psi = plant.get(["phi", "theta", "w", "mu", "psi"])
    assert phi == pytest.approx(-math.atan(c), abs=2e-3)
    assert abs(theta) < 0.02 and abs(psi) < 0.02 and abs(w) < 0.1
    assert mu == pytest.approx(math.atan(p["Kt"] / p["Kf"] / p["l1"]), abs=0.01)


def test_rotor_speed_saturates(make_tri, tri_params: dict) -> None:
    plant = make_tri(2)
    plant.initialize(noise_on=0.0)
    plant.set(thrust_sp=1.0, phi_sp=0.5)
    for _ in range(50):
        plant.step(0.01)
    oms = plant.get(["om1", "om2", "om3", "sat"])
    assert max(oms[:3]) <= tri_params["omega_max"] + 1e-9 and oms[3] == 1.0


def test_noise_is_seeded(make_tri, tri_params: dict) -> None:
    def sample(seed: float) -> np.ndarray:
        plant = make_tri(2)
        plant.initialize(noise_seed=seed)
        rows = []
        for _ in range(200):
            plant.set(thrust_sp=0.39, phi_sp=-0.0587)
            plant.step(0.01)
            rows.append(np.subtract(plant.get(["x_m", "u_m"]), plant.get(["x", "u"])))
        return np.array(rows)
    a, b, c = sample(3.0), sample(3.0), sample(4.0)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert np.std(a[:, 0]) == pytest.approx(tri_params["sigma_pos"], rel=0.25)
    assert np.std(a[:, 1]) == pytest.approx(tri_params["sigma_vel"], rel=0.25)
