"""Fig. 5's comparison in numbers: tracking error, overshoot, settling and control effort of
the square under wind for the three controllers (offline loop, the scenarios' settings).

Why offline: overshoot per corner needs the leg timing, which the testbench's generic
metrics do not know; the loop is the same FMU and the same ``make_step``.

    python -m controllers.helicopter.analysis [--case square|hover]
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from controllers.helicopter.references import command
from controllers.helicopter.runtime import MODES, HeliController
from controllers.helicopter.simulate import simulate
from fmus.build import ensure_fmu

__all__ = ["hover_metrics", "square_metrics", "square_run"]

LEG, T0, BAND = 10.0, 5.0, 0.05  # s, s, m (settling band)


def square_run(mode: str, duration: float = 45.0) -> dict[str, np.ndarray]:
    """The square_wind_<mode> scenario, offline."""
    ctrl = HeliController(mode, command("square"))
    return simulate(ctrl, ensure_fmu("helicopter", 2), duration,
                    {"uncertainty": 0.2, "wind_n": 5.0}, {"x": -1.0, "y": -1.0})


def square_metrics(r: dict[str, np.ndarray]) -> dict[str, float]:
    """RMSE against the prefiltered reference; per leg, overshoot beyond the new corner along
    the moved axis (m, the worst leg), settling into +-BAND of the corner (s after the step,
    the worst leg); effort = mean of the squared cyclic commands; steady offset = distance
    from the corner at the end of each leg (the worst)."""
    t = r["t"]
    e = np.sqrt((r["x"] - r["ref_x"]) ** 2 + (r["y"] - r["ref_y"]) ** 2
                + (r["z"] - r["ref_z"]) ** 2)
    over, settle, offset = 0.0, 0.0, 0.0
    k = 0
    while T0 + k * LEG < t[-1] - 1.0:
        i0 = np.searchsorted(t, T0 + k * LEG)
        i1 = min(np.searchsorted(t, T0 + (k + 1) * LEG), t.size) - 1
        cx, cy = command("square")(t[i0] + 1e-6)[0][:2]
        px, py = command("square")(t[i0] - 1e-6)[0][:2]
        for pos, c, p in ((r["x"], cx, px), (r["y"], cy, py)):
            if c != p:
                beyond = np.sign(c - p) * (pos[i0:i1] - c)
                over = max(over, float(beyond.max(initial=0.0)))
        dist = np.hypot(r["x"][i0:i1] - cx, r["y"][i0:i1] - cy)
        outside = np.nonzero(dist > BAND)[0]
        settle = max(settle, float(t[i0 + outside[-1]] - t[i0]) if outside.size else 0.0)
        offset = max(offset, float(dist[-1]))
        k += 1
    return {"rmse_pos_m": float(np.sqrt(np.mean(e ** 2))), "overshoot_m": over,
            "settling_s": settle, "end_offset_m": offset,
            "effort_cyclic": float(np.mean(r["d_lat"] ** 2 + r["d_lon"] ** 2)),
            "max_cyclic": float(np.max(np.abs(np.r_[r["d_lat"], r["d_lon"]])))}


def hover_metrics(duration: float = 100.0) -> dict[str, dict[str, float]]:
    """Figs. 7-10 offline (hover_gust_dobc.toml's settings): per phase (ENMPC alone, observer
    on, gust) the mean position error, the mean |d-hat - d| of the force estimate and the
    largest roll/pitch."""
    ctrl = HeliController("dobc", command("hover:alt=0.5"), dob_on=25.0)
    r = simulate(ctrl, ensure_fmu("helicopter", 2), duration,
                 {"uncertainty": 0.2, "trim_lat": 0.01, "trim_lon": -0.01, "gust_speed": 3.0,
                  "gust_t_on": 60.0}, {"z": -0.5})
    out = {}
    for name, a, b in (("enmpc_15_25s", 15.0, 25.0), ("dobc_40_60s", 40.0, 60.0),
                       ("gust_70_100s", 70.0, duration)):
        m = (r["t"] >= a) & (r["t"] < b)
        pos = np.sqrt(r["x"][m] ** 2 + r["y"][m] ** 2 + (r["z"][m] + 0.5) ** 2)
        est = np.hypot(r["dhat_x"][m] - r["dist_x"][m], r["dhat_y"][m] - r["dist_y"][m])
        out[name] = {"mean_pos_err_m": float(pos.mean()), "mean_est_err": float(est.mean()),
                     "mean_dist_x": float(r["dist_x"][m].mean()),
                     "max_tilt_rad": float(max(np.abs(r["phi"][m]).max(),
                                               np.abs(r["theta"][m]).max()))}
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the three controllers' metrics as JSON."""
    ap = argparse.ArgumentParser(prog="controllers.helicopter.analysis", description=__doc__)
    ap.add_argument("--case", choices=("square", "hover"), default="square")
    args = ap.parse_args(argv)
    out: dict = (hover_metrics() if args.case == "hover" else
                 {m: square_metrics(square_run(m)) for m in MODES if m != "nmpc"})
    json.dump(out, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
