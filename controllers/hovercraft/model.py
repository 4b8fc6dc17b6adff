"""Nominal hovercraft model for the controllers (equations: docs/hovercraft_model.md).

The numbers come only from ``fmus/hovercraft/params.toml`` so the controller's model and the
FMU plant can never drift apart; this module never hard-codes a parameter value.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import casadi as ca

import fmus

STATE_NAMES: tuple[str, ...] = ("x", "y", "psi", "u", "v", "r")
INPUT_NAMES: tuple[str, ...] = ("tau_u", "tau_r")
NX = len(STATE_NAMES)
NU = len(INPUT_NAMES)


def default_params_path() -> Path:
    """The parameter file shipped with the hovercraft FMU sources (found via the package)."""
    return Path(fmus.__file__).parent / "hovercraft" / "params.toml"


def load_params(path: Path | None = None) -> dict[str, float]:
    """Read the plant parameters and the initial state from the TOML file.

    Returns ``{name: value}`` for every ``[parameters.*]`` entry plus the ``[initial]`` state
    under the keys ``x0_<state>`` (e.g. ``x0_y``), prefixed so state names cannot clash with
    parameter names.
    """
    path = default_params_path() if path is None else Path(path)
    with path.open("rb") as fh:
        data = tomllib.load(fh)
    out: dict[str, float] = {}
    for name, entry in data.get("parameters", {}).items():
        out[name] = float(entry["value"])
    for name, value in data.get("initial", {}).items():
        out[f"x0_{name}"] = float(value)
    return out


def initial_state(params: dict[str, float]) -> list[float]:
    """The ``[initial]`` state X(0) as a list in STATE_NAMES order."""
    return [params[f"x0_{n}"] for n in STATE_NAMES]


def _rhs_expr(
    x: ca.SX | ca.MX,
    u: ca.SX | ca.MX,
    params: dict[str, float],
    scale: float = 0.0,
    dist: ca.SX | ca.MX | None = None,
) -> ca.SX | ca.MX:
    """Right-hand side with uncertainty scale ``scale`` and optional disturbance vector.

    ``dist`` = [F_wave_u, F_wave_v, M_wave_r, a_wind_u, a_wind_v, a_wind_r] (forces and
    accelerations as in the doc); ``None`` means no disturbance (the nominal model).
    """
    k = 1.0 + scale
    m, jz = params["m"] * k, params["Jz"] * k
    xu, xuu = params["Xu"] * k, params["Xuu"] * k
    yv, yvv = params["Yv"] * k, params["Yvv"] * k
    nr, nrr = params["Nr"] * k, params["Nrr"] * k
    psi, su, sv, r = x[2], x[3], x[4], x[5]
    tau_u, tau_r = u[0], u[1]
    if dist is None:
        fwu = fwv = mwr = awu = awv = awr = 0.0
    else:
        fwu, fwv, mwr, awu, awv, awr = (dist[i] for i in range(6))
    c, s = ca.cos(psi), ca.sin(psi)
    return ca.vertcat(
        su * c - sv * s,
        su * s + sv * c,
        r,
        sv * r + (-xu * su - xuu * ca.fabs(su) * su + tau_u + fwu) / m + awu,
        -su * r + (-yv * sv - yvv * ca.fabs(sv) * sv + fwv) / m + awv,
        (-nr * r - nrr * ca.fabs(r) * r + tau_r + mwr) / jz + awr,
    )


def nominal_rhs(params: dict[str, float]) -> ca.Function:
    """Continuous nominal model f(x, u) -> xdot: uncertainty 0, no disturbance, no saturation."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    return ca.Function("f", [x, u], [_rhs_expr(x, u, params)], ["x", "u"], ["xdot"])
