"""The field robot's fault campaign as a table: tracking and the learnt traction against truth.

    .venv/bin/python campaigns/field_robot_faults.py runs/field-robot-faults [--json out.json]

Per case (the campaign's `summary.json` and each run's log): the mean Euclidean error to the
path (the bench's `mean_euclidean_m`: the reference is the nearest path point), the verdict,
and for the NMHE the estimated alpha, kappa and v against the truth, as means over the last
4 s (one estimator window) before the robot enters the low-traction patch, and over the last
4 s on it (the truth is constant there: the patch is 15 m < x < 30 m of the first straight
and arc, from fmus/field_robot/params.toml). `worst` is the largest |alpha_hat - alpha| or
|kappa_hat - kappa| after the first window, `on_bound` the share of samples with an estimate
on its bound (0 or 1): a diverging estimator ends there.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from table_cli import table_main

from controllers.field_robot.model import load_params
from testbench.log.reader import read_log

WINDOW_S = 4.0  # the NMHE's horizon (M = 20 at 0.2 s)


def _series(run: Path) -> dict[str, np.ndarray]:
    """t, x and the estimates per controller sample (the measured x decides on the patch)."""
    est: dict[str, dict[float, float]] = {"alpha_hat": {}, "kappa_hat": {}, "v_hat": {}}
    xs: dict[float, float] = {}
    for m in read_log(run / "log.mcap", topics=["/plant/state", "/controller/telemetry"]):
        d = m.data
        if m.topic == "/plant/state":
            xs[round(d["t"], 6)] = d["signals"]["x"]
        elif d["name"] in est:
            est[d["name"]][round(d["sample_t"], 6)] = d["value"]
    t = np.array(sorted(est["alpha_hat"]))
    out = {"t": t, "x": np.array([xs.get(k, np.nan) for k in t])}
    out.update({k: np.array([v.get(k2, np.nan) for k2 in t]) for k, v in est.items()})
    return out


def estimates(run: Path) -> dict:
    """Estimates against the truth before and on the patch, the worst error, time on bounds."""
    p = load_params()
    s = _series(run)
    on = (s["x"] > p["patch_x_lo"]) & (s["x"] < p["patch_x_hi"])
    if not on.any():
        return {}
    enter = s["t"][np.argmax(on)]
    leave = s["t"][len(on) - 1 - np.argmax(on[::-1])]
    before = (s["t"] > enter - WINDOW_S) & (s["t"] <= enter)
    during = (s["t"] > leave - WINDOW_S) & (s["t"] <= leave) & on
    truth_a = np.where(on, p["alpha_patch"], p["alpha_nom"])
    truth_k = np.where(on, p["kappa_patch"], p["kappa_nom"])
    late = s["t"] > WINDOW_S
    worst = max(np.nanmax(np.abs(s["alpha_hat"] - truth_a)[late]),
                np.nanmax(np.abs(s["kappa_hat"] - truth_k)[late]))
    bound = np.isclose(s["alpha_hat"], 0, atol=1e-6) | np.isclose(s["alpha_hat"], 1, atol=1e-6)
    bound |= np.isclose(s["kappa_hat"], 0, atol=1e-6) | np.isclose(s["kappa_hat"], 1, atol=1e-6)
    return {
        "before": {k: float(np.nanmean(s[k][before])) for k in ("alpha_hat", "kappa_hat", "v_hat")},
        "patch": {k: float(np.nanmean(s[k][during])) for k in ("alpha_hat", "kappa_hat", "v_hat")},
        "truth": {"before": [p["alpha_nom"], p["kappa_nom"]],
                  "patch": [p["alpha_patch"], p["kappa_patch"]], "v": p["v"]},
        "worst_error": float(worst), "on_bound": float(np.mean(bound[late])),
    }


def rows(out: Path) -> dict[str, dict]:
    summary = json.loads((out / "summary.json").read_text())
    res = {}
    for case in summary["cases"]:
        m = case.get("metrics") or {}
        row = {"verdict": case["verdict"], "mean_euclidean_m": m.get("mean_euclidean_m"),
               "saturation_fraction": m.get("saturation_fraction")}
        if case["id"].endswith("nmhe"):
            row.update(estimates(out / case["run_dir"]))
        res[case["id"]] = row
    return res


def table(r: dict[str, dict]) -> str:
    lines = ["| fault | mean error to the path NMPC / NMHE (m) | alpha, kappa before the patch "
             "(true 0.95, 0.9) | alpha, kappa on the patch (true 0.7, 0.6) | v (true 1.0) | "
             "worst error, time on a bound |", "|---|---|---|---|---|---|"]
    faults = dict.fromkeys(k.rsplit("-", 1)[0] for k in r)
    for f in faults:
        a, b = r.get(f"{f}-nmpc", {}), r.get(f"{f}-nmhe", {})

        def err(row: dict) -> str:
            e = row.get("mean_euclidean_m")
            return "-" if e is None else f"{e:.3f}" + ("" if row["verdict"] == "pass" else
                                                      f" ({row['verdict']})")
        if "patch" in b:
            pre, on = b["before"], b["patch"]
            est = (f"{pre['alpha_hat']:.3f}, {pre['kappa_hat']:.3f} | {on['alpha_hat']:.3f}, "
                   f"{on['kappa_hat']:.3f} | {on['v_hat']:.3f} | {b['worst_error']:.2f}, "
                   f"{100 * b['on_bound']:.0f} %")
        else:
            est = "- | - | - | -"
        lines.append(f"| {f} | {err(a)} / {err(b)} | {est} |")
    return "\n".join(lines)


def _missing(out: Path) -> str | None:
    if (out / "summary.json").is_file():
        return None
    return (f"field_robot_faults: {out / 'summary.json'}: no campaign summary there "
            "(expected the --out folder of `hilbench campaign`)")


def main(argv: list[str] | None = None) -> int:
    return table_main(__doc__, rows, table, _missing, argv)


if __name__ == "__main__":
    sys.exit(main())
