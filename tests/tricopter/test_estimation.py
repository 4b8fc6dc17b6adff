"""The NMHE recovers a known mass (and wind forces) from simulated, noisy data; the NMPC's
RTI agrees with IPOPT on the same problem."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.tricopter.nmhe import NmheSettings, TricopterNMHE, estimator_map
from controllers.tricopter.nmpc import NmpcSettings, TricopterNMPC
from controllers.tricopter.references import reference

DT = 0.01


def simulate(params: dict, truth: tuple[float, float, float], seconds: float, seed: int):
    """Body velocities under an exciting attitude/thrust sequence, integrated finely (10
    RK4 substeps, the estimator uses 1), with seeded mocap-like noise on what is measured."""
    rng = np.random.default_rng(seed)
    G = estimator_map(params, DT, 10)
    xi = np.array([0.0, 0.0, 0.0, *truth])
    g = params["g"]
    rows = []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        att = np.array([0.08 * math.sin(1.3 * t), 0.06 * math.sin(0.9 * t + 1.0)])
        rates = np.array([0.1 * math.cos(1.3 * t), 0.05 * math.cos(0.9 * t + 1.0), 0.0])
        fz = truth[0] * g * (1.0 + 0.1 * math.sin(2.1 * t))
        rows.append((xi[:3] + rng.normal(0.0, 0.01, 3),
                     np.concatenate((att + rng.normal(0.0, 0.005, 2),
                                     rates + rng.normal(0.0, 0.01, 3))), fz))
        xi = np.asarray(G(xi, np.zeros(6), np.concatenate((att, [fz], rates)))).ravel()
    return rows


def run(nmhe: TricopterNMHE, rows) -> list[np.ndarray]:
    out, thrust_prev = [], None
    for y, known, fz in rows:
        est, _ = nmhe.make_step(y, known, thrust_prev)
        thrust_prev = fz
        out.append(est)
    return out


def test_nmhe_recovers_a_known_mass(tri_params: dict) -> None:
    """Truth 1.60 kg, prior 1.85 kg (paper Eq. 18): after 3 s within 15 g."""
    nmhe = TricopterNMHE(NmheSettings(estimate_forces=False), tri_params)
    est = run(nmhe, simulate(tri_params, (1.60, 0.0, 0.0), 3.0, seed=11))
    assert est[0][0] == pytest.approx(1.85)
    tail = np.array(est[-50:])
    assert np.mean(tail[:, 0]) == pytest.approx(1.60, abs=0.015)
    assert np.all(np.abs(tail[:, 1:]) < 1e-9)


def test_nmhe_recovers_mass_and_wind_forces_within_bounds(tri_params: dict) -> None:
    nmhe = TricopterNMHE(NmheSettings(), tri_params)
    est = np.array(run(nmhe, simulate(tri_params, (1.75, 1.2, -0.8), 4.0, seed=12)))
    assert np.mean(est[-50:], axis=0) == pytest.approx([1.75, 1.2, -0.8], abs=0.05)
    assert np.all(est[:, 0] >= 1.35 - 1e-9) and np.all(est[:, 0] <= 2.0 + 1e-9)
    assert np.all(np.abs(est[:, 1:]) <= 4.0 + 1e-9)


def test_nmpc_rti_converges_to_ipopt(tri_params: dict) -> None:
    """Repeated RTIs at one time (each from the shifted previous iterate) reach IPOPT's
    solution of the same NLP."""
    ref = reference("payload_drop")
    x = np.array([0.05, -0.02, 1.45, 0.1, 0.0, -0.05])
    est, rates = np.array([1.9, 0.0, 0.0]), np.zeros(3)
    rti = TricopterNMPC(NmpcSettings(), tri_params, ref)
    for _ in range(8):
        u, _ = rti.make_step(2.0, x, rates, est)
    ip = TricopterNMPC(NmpcSettings(solver="ipopt"), tri_params, ref)
    u_ip, info = ip.make_step(2.0, x, rates, est)
    assert info["status"] == "Solve_Succeeded"
    assert u == pytest.approx(u_ip, abs=0.02 * max(1.0, float(np.max(np.abs(u_ip)))))
