"""Nominal helicopter model of the controllers (paper 002, Eqs. 1-7; docs/helicopter.md).

Why its own module: the numbers come only from ``fmus/helicopter/params.toml``, so the model
the controller inverts and the FMU plant cannot drift apart. The controller's model is the
paper's: quasi-steady flapping (Eq. 5), no translational drag (it is the disturbance d), and
the collective extended by two integrators (``col``, ``cold``) so that ``col''`` is an input.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import casadi as ca

import fmus

__all__ = ["MEASURED", "NX", "load_params", "nominal_rhs", "torque_gain"]

MEASURED = ("x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r")
NX = len(MEASURED) + 2  # + col, cold (dynamic extension, Sec. 3.1)


def load_params(path: Path | None = None) -> dict[str, float]:
    """``{name: value}`` of every ``[parameters.*]`` of the helicopter's params.toml."""
    path = Path(fmus.__file__).parent / "helicopter" / "params.toml" if path is None else path
    with Path(path).open("rb") as fh:
        data = tomllib.load(fh)
    return {k: float(e["value"]) for k, e in data["parameters"].items()}


def torque_gain(P: dict[str, float]) -> ca.DM:  # noqa: N803
    """G_t of Eq. 47: [[L_lat, L_lon, 0], [M_lat, M_lon, 0], [0, 0, N_ped]] (Eq. 7)."""
    l_lat = P["L_a"] * P["A_lat"] + P["L_b"] * P["B_lat"]
    l_lon = P["L_a"] * P["A_lon"] + P["L_b"] * P["B_lon"]
    m_lat = P["M_a"] * P["A_lat"] + P["M_b"] * P["B_lat"]
    m_lon = P["M_a"] * P["A_lon"] + P["M_b"] * P["B_lon"]
    return ca.DM([[l_lat, l_lon, 0.0], [m_lat, m_lon, 0.0], [0.0, 0.0, P["N_ped"]]])


def rotation(phi: ca.SX, theta: ca.SX, psi: ca.SX) -> ca.SX:
    """R(Theta) of Eq. 2, body to NED."""
    cf, sf, ct, st, cp, sp = (ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta),
                              ca.cos(psi), ca.sin(psi))
    return ca.vertcat(
        ca.horzcat(ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
        ca.horzcat(ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
        ca.horzcat(-st, sf * ct, cf * ct))


def drift_parts(X: ca.SX, df: ca.SX, P: dict[str, float]) -> tuple[ca.SX, ca.SX]:  # noqa: N803
    """(V', Omega') of the nominal model without the cyclic/pedal inputs: what the observer's
    f(x) is (Eq. 43), with the collective ``col`` = X[12] as a state."""
    V, ang, om, col = X[3:6], X[6:9], X[9:12], X[12]
    R = rotation(ang[0], ang[1], ang[2])
    thrust = -P["g"] + P["Z_w"] * V[2] + P["Z_col"] * col
    vdot = -ca.cross(om, V) + P["g"] * R[2, :].T + ca.vertcat(0, 0, thrust) + df
    p, q, r = om[0], om[1], om[2]
    t = P["tau_f"]
    odot = ca.vertcat(
        q * r * (P["Iyy"] - P["Izz"]) / P["Ixx"] - t * (P["L_a"] * q + P["L_b"] * p),
        p * r * (P["Izz"] - P["Ixx"]) / P["Iyy"] - t * (P["M_a"] * q + P["M_b"] * p),
        p * q * (P["Ixx"] - P["Iyy"]) / P["Izz"] + P["N_r"] * r + P["N_col"] * col)
    return vdot, odot


def nominal_rhs(X: ca.SX, ut: ca.SX, df: ca.SX, P: dict[str, float]) -> ca.SX:  # noqa: N803
    """X' of the extended nominal model (Eq. 8 with Eq. 6): X = [P, V, Theta, Omega, col,
    cold], ut = [lat + d_lat, lon + d_lon, col'', ped + d_ped] (the paper's u-tilde)."""
    V, ang, om = X[3:6], X[6:9], X[9:12]
    R = rotation(ang[0], ang[1], ang[2])
    phi, theta = ang[0], ang[1]
    Q = ca.vertcat(
        ca.horzcat(1, ca.sin(phi) * ca.tan(theta), ca.cos(phi) * ca.tan(theta)),
        ca.horzcat(0, ca.cos(phi), -ca.sin(phi)),
        ca.horzcat(0, ca.sin(phi) / ca.cos(theta), ca.cos(phi) / ca.cos(theta)))
    vdot, odot = drift_parts(X, df, P)
    odot = odot + ca.mtimes(torque_gain(P), ca.vertcat(ut[0], ut[1], ut[3]))
    return ca.vertcat(ca.mtimes(R, V), vdot, ca.mtimes(Q, om), odot, X[13], ut[2])
