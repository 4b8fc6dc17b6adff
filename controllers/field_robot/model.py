"""The field robot's kinematic model (paper 004): x' = alpha v cos psi, y' = alpha v sin psi,
psi' = kappa r (NED, psi clockwise from north); numbers from fmus/field_robot/params.toml."""

from __future__ import annotations

import tomllib
from pathlib import Path

import casadi as ca

import fmus


def load_params(path: Path | None = None) -> dict[str, float]:
    """``{name: value}`` of every [parameters.*] entry of the plant's parameter file."""
    path = Path(fmus.__file__).parent / "field_robot" / "params.toml" if path is None else path
    with Path(path).open("rb") as fh:
        return {k: float(v["value"]) for k, v in tomllib.load(fh)["parameters"].items()}


def shooting_map(dt: float, substeps: int, noise: bool) -> ca.Function:
    """RK4 of the kinematics over dt. NMPC: G(s = [x, y, psi], c = [r], par = [v, a, k]).
    NMHE (``noise``): s = [x, y, psi, v, a, k], c = process noise (6), par = [r]."""
    s = ca.SX.sym("s", 6 if noise else 3)
    c = ca.SX.sym("c", 6 if noise else 1)
    par = ca.SX.sym("par", 1 if noise else 3)
    if noise:
        r, (v, a, k) = par[0], (s[3], s[4], s[5])
    else:
        r, (v, a, k) = c[0], (par[0], par[1], par[2])

    def f(z):
        return ca.vertcat(a * v * ca.cos(z[2]), a * v * ca.sin(z[2]), k * r)

    h = dt / substeps
    z = s[:3]
    for _ in range(substeps):
        k1 = f(z)
        k2 = f(z + h / 2 * k1)
        k3 = f(z + h / 2 * k2)
        k4 = f(z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    out = ca.vertcat(z, s[3:]) + c if noise else z
    return ca.Function("G", [s, c, par], [out])
