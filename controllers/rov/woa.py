"""Whale optimisation algorithm (paper Sec. 2.3) and the depth-PID tuning command.

WOA (Mirjalili & Lewis 2016, as the paper writes it): whales p_i move relative to the best
p*: encircling p <- p* - omega |gamma p* - p| (|omega| < 1), searching p <- p_rand -
omega |gamma p_rand - p| (|omega| >= 1), or the spiral p <- |p* - p| e^(d k) cos(2 pi k) + p*
(probability 1/2), with omega = 2 mu r - mu, gamma = 2 r, mu falling linearly 2 -> 0. Seeded
(numpy Generator), positions clipped to the bounds.

Tuning: minimise ISE = integral (z - z_d)^2 dt of the depth loop (DepthPid logic, T5 = T6,
the nominal heave model with the thrust lag and saturation, RK4 at the 10 ms sample) on a
docking-like case: start 0.5 m below a min-snap-like depth reference from 2 m to 0 m.
All whales are simulated at once (vectorised).

    python -m controllers.rov.woa --out controllers/rov/depth_pid_gains.toml [--seed N]
        [--iterations 40] [--whales 20]
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from controllers.rov.model import load_params, mass_diag

GAIN_BOUNDS = ((0.0, 5000.0), (0.0, 500.0), (0.0, 5000.0))  # Kp, Ki, Kd


def woa_minimize(
    f: Callable[[np.ndarray], np.ndarray],
    bounds: np.ndarray,
    n_whales: int = 20,
    iterations: int = 40,
    seed: int = 0,
    spiral_d: float = 1.0,
) -> tuple[np.ndarray, float, list[float]]:
    """Minimise ``f`` (vectorised: (n, dim) -> (n,)) in the box; (best, value, history)."""
    b = np.asarray(bounds, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or np.any(b[:, 0] >= b[:, 1]):
        raise ValueError(f"bounds must be (dim, 2) with lo < hi, got {b!r}")
    if n_whales < 2 or iterations < 1:
        raise ValueError("n_whales must be >= 2 and iterations >= 1")
    rng = np.random.default_rng(seed)
    lo, hi = b[:, 0], b[:, 1]
    dim = len(lo)
    pos = lo + rng.random((n_whales, dim)) * (hi - lo)
    fit = f(pos)
    ib = int(np.argmin(fit))
    best, best_f = pos[ib].copy(), float(fit[ib])
    history = [best_f]
    for it in range(iterations):
        mu = 2.0 - 2.0 * it / iterations
        new = np.empty_like(pos)
        for i in range(n_whales):
            omega = 2.0 * mu * rng.random(dim) - mu
            gamma = 2.0 * rng.random(dim)
            if rng.random() < 0.5:
                if np.all(np.abs(omega) < 1.0):
                    new[i] = best - omega * np.abs(gamma * best - pos[i])
                else:
                    pr = pos[rng.integers(n_whales)]
                    new[i] = pr - omega * np.abs(gamma * pr - pos[i])
            else:
                k = rng.uniform(-1.0, 1.0)
                new[i] = (np.abs(best - pos[i]) * math.exp(spiral_d * k)
                          * math.cos(2 * math.pi * k) + best)
        pos = np.clip(new, lo, hi)
        fit = f(pos)
        ib = int(np.argmin(fit))
        if fit[ib] < best_f:
            best, best_f = pos[ib].copy(), float(fit[ib])
        history.append(best_f)
    return best, best_f, history


def depth_ise(
    gains: np.ndarray,
    params: dict[str, float],
    duration: float = 20.0,
    dt: float = 0.01,
    z0_offset: float = 0.5,
) -> np.ndarray:
    """ISE of the depth loop for each row [Kp, Ki, Kd] of ``gains`` (vectorised)."""
    g = np.atleast_2d(np.asarray(gains, dtype=float))
    kp, ki, kd = g[:, 0], g[:, 1], g[:, 2]
    m33 = mass_diag(params)[2]
    cz = math.cos(params["zeta"])
    umax, tau_l = params["thrust_max"], params["thrust_tau"]
    n = round(duration / dt)
    t_ref = 40.0  # depth 2 m -> 0 in 40 s, smooth rest-to-rest (min-snap shape)

    def zref(t: float) -> tuple[float, float]:
        s = min(max(t / t_ref, 0.0), 1.0)
        shape = 35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7
        dshape = (140 * s**3 - 420 * s**4 + 420 * s**5 - 140 * s**6) / t_ref
        return 2.0 - 2.0 * shape, -2.0 * dshape

    def f(z: np.ndarray, w: np.ndarray, thr: np.ndarray, cmd: np.ndarray):
        dw = (2 * cz * thr - (params["Zw"] + params["Zww"] * np.abs(w)) * w) / m33
        return w, dw, (cmd - thr) / tau_l

    z = np.full(len(g), 2.0 + z0_offset)
    w = np.zeros(len(g))
    thr = np.zeros(len(g))
    integ = np.zeros(len(g))
    ise = np.zeros(len(g))
    k_alloc = 1.0 / (2.0 * cz)
    for k in range(n):
        zd, dzd = zref(k * dt)
        e = zd - z
        ise += e * e * dt
        u = (kp * e + ki * (integ + e * dt) + kd * (dzd - w)) * k_alloc
        integ = np.where(np.abs(u) < umax, integ + e * dt, integ)
        cmd = np.clip(u, -umax, umax)
        a1 = f(z, w, thr, cmd)
        a2 = f(z + dt / 2 * a1[0], w + dt / 2 * a1[1], thr + dt / 2 * a1[2], cmd)
        a3 = f(z + dt / 2 * a2[0], w + dt / 2 * a2[1], thr + dt / 2 * a2[2], cmd)
        a4 = f(z + dt * a3[0], w + dt * a3[1], thr + dt * a3[2], cmd)
        z = z + dt / 6 * (a1[0] + 2 * a2[0] + 2 * a3[0] + a4[0])
        w = w + dt / 6 * (a1[1] + 2 * a2[1] + 2 * a3[1] + a4[1])
        thr = thr + dt / 6 * (a1[2] + 2 * a2[2] + 2 * a3[2] + a4[2])
    return np.where(np.isfinite(ise), ise, np.inf)


def tune(seed: int = 0, iterations: int = 40, whales: int = 20) -> dict:
    """Run WOA on the depth ISE; returns gains, ISE and the convergence history."""
    params = load_params()
    best, val, hist = woa_minimize(lambda g: depth_ise(g, params), np.array(GAIN_BOUNDS),
                                   n_whales=whales, iterations=iterations, seed=seed)
    return {"Kp": float(best[0]), "Ki": float(best[1]), "Kd": float(best[2]), "ise": val,
            "history": hist, "seed": seed, "iterations": iterations, "whales": whales}


def write_gains(path: Path, res: dict) -> None:
    """The gains file DepthPidSettings.from_file reads (with the run's provenance)."""
    text = (
        "# Depth PID gains from the WOA tuning command (do not edit by hand: re-run it)\n"
        f"# python -m controllers.rov.woa --seed {res['seed']} --iterations "
        f"{res['iterations']} --whales {res['whales']}\n"
        f"# ISE on the tuning case: {res['ise']:.6g} m^2 s\n"
        "[gains]\n"
        f"Kp = {res['Kp']!r}\nKi = {res['Ki']!r}\nKd = {res['Kd']!r}\n"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m controllers.rov.woa", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True, help="gains TOML to write")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--whales", type=int, default=20)
    args = ap.parse_args(argv)
    res = tune(args.seed, args.iterations, args.whales)
    write_gains(args.out, res)
    print(f"Kp={res['Kp']:.4g} Ki={res['Ki']:.4g} Kd={res['Kd']:.4g} ISE={res['ise']:.6g} "
          f"-> {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
