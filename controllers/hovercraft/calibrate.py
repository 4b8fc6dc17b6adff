"""Calibrate the event trigger's mu, L_p and the terminal set's eps from a DMPC run's log.

    python -m controllers.hovercraft.calibrate runs/<run>/log.mcap --reference case1 \\
        --out scenarios/etmpc/calib_case1.json

The paper gives no values for mu, L_p or eps (L58, L84-87). Rules (docs/hovercraft_etmpc.md):

* mu: the per-step deviation bound of Eq. (18), so the **maximum** over the run of the
  one-step prediction error ||y(k+1) - C F(x(k), u(k))|| of the controller's own nominal
  model F (RK4, the NMPC's substeps), y = (x, y, psi), x(k) the sampled plant state and u(k)
  the command applied for that sample (both read from the log);
* L_p: the Lipschitz constant of the nominal f in x, as the ``percentile`` (default 95) of
  the spectral norm ||df/dx(x(k), u(k))|| over the run's samples (the maximum is set by a
  single transient sample; a Lipschitz bound that held for 95 % of the run is what the
  threshold's exponential growth needs, not its worst sample);
* eps: the radius of P_f = {||y - y_ref||_P <= eps}, as the **median** tracking error
  ||y(k) - y_ref(k)||_P of the run: the error the fixed-horizon DMPC achieves half the time.

Reads the log with the ``mcap`` package alone (the controller never imports the testbench);
the topics and fields it reads (/plant/state, /plant/inputs) are the log's documented schema.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import casadi as ca
import numpy as np
from mcap.reader import make_reader

from controllers.common.integrators import rk4_step
from controllers.common.references import parse_reference
from controllers.hovercraft.model import INPUT_NAMES, NX, STATE_NAMES, load_params, nominal_rhs
from controllers.hovercraft.nmpc import NY, NmpcSettings, wrap_angle


def read_samples(log: Path, h: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t_k, x_k, u_k, x_{k+1}) at the samples with a state row, a controller command and
    a state row one period later."""
    states: dict[int, list[float]] = {}
    inputs: dict[int, list[float]] = {}
    with log.open("rb") as fh:
        for _, channel, msg in make_reader(fh).iter_messages(
                topics=["/plant/state", "/plant/inputs"]):
            d = json.loads(msg.data)
            if channel.topic == "/plant/state":
                k = round(d["t"] / h)
                if math.isclose(k * h, d["t"], abs_tol=1e-6):
                    states[k] = [d["signals"][n] for n in STATE_NAMES]
            elif d.get("source", "controller") == "controller":
                k = round(d["sample_t"] / h)
                if all(d["signals"].get(n) is not None for n in INPUT_NAMES):
                    inputs.setdefault(k, [d["signals"][n] for n in INPUT_NAMES])
    ks = sorted(k for k in inputs if k in states and k + 1 in states)
    if len(ks) < 2:
        raise ValueError(f"{log}: fewer than 2 samples with a state and a command")
    return (h * np.array(ks, float), np.array([states[k] for k in ks]),
            np.array([inputs[k] for k in ks]), np.array([states[k + 1] for k in ks]))


def calibrate(log: Path, reference: str, h: float = 0.1, percentile: float = 95.0) -> dict:
    """mu, L_p and eps from one run's log by the module's rules; JSON-able."""
    params = load_params()
    s = NmpcSettings(h=h)
    f = nominal_rhs(params)
    step = rk4_step(f, h, s.substeps)
    xs = ca.SX.sym("x", NX)
    us = ca.SX.sym("u", len(INPUT_NAMES))
    jac = ca.Function("J", [xs, us], [ca.jacobian(f(xs, us), xs)])
    t, x, u, nxt = read_samples(log, h)
    errs, norms = [], []
    for k in range(len(t)):
        pred = np.asarray(step(x[k], u[k])).ravel()
        e = nxt[k, :NY] - pred[:NY]
        e[2] = wrap_angle(float(e[2]))
        errs.append(float(np.linalg.norm(e)))
        norms.append(float(np.linalg.norm(np.asarray(jac(x[k], u[k])), 2)))
    ref = parse_reference(reference).at(t)
    e_ref = x[:, :NY] - ref
    e_ref[:, 2] = np.angle(np.exp(1j * e_ref[:, 2]))
    track = np.sqrt(np.sum(np.array(s.P) * e_ref * e_ref, axis=1))
    return {"mu": max(errs), "L_p": float(np.percentile(norms, percentile)),
            "eps": float(np.median(track)), "h": h, "samples": len(t),
            "percentile": percentile, "reference": reference, "log": str(log),
            "one_step_error_p50": float(np.median(errs)),
            "jacobian_norm_max": max(norms),
            "rules": "mu = max one-step output prediction error; L_p = percentile of "
                     "||df/dx||_2; eps = median ||y - y_ref||_P (controllers/hovercraft/"
                     "calibrate.py)"}


def load_calibration(path: Path) -> dict[str, float]:
    """mu, L_p, eps from a file this command wrote (ValueError naming what is missing)."""
    data = json.loads(Path(path).read_text())
    missing = [k for k in ("mu", "L_p", "eps") if not isinstance(data.get(k), (int, float))]
    if missing:
        raise ValueError(f"{path}: calibration without {', '.join(missing)}")
    return {k: float(data[k]) for k in ("mu", "L_p", "eps")}


def main(argv: list[str] | None = None) -> int:
    """Write the calibration JSON (and print it); 2 with one line on a bad input."""
    ap = argparse.ArgumentParser(prog="controllers.hovercraft.calibrate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log", type=Path, help="a DMPC run's log.mcap (or its run folder)")
    ap.add_argument("--reference", default="case1", help="the run's reference, as the "
                    "controller's --reference")
    ap.add_argument("--period", type=float, default=0.1)
    ap.add_argument("--percentile", type=float, default=95.0)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    log = args.log / "log.mcap" if args.log.is_dir() else args.log
    try:
        result = calibrate(log, args.reference, args.period, args.percentile)
    except (OSError, ValueError, KeyError) as exc:
        print(f"controllers.hovercraft.calibrate: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(result, indent=2) + "\n"
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
