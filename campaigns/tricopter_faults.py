"""The tricopter's fault campaign as a table: tracking, and the learnt m, F_xDist, F_yDist
against the logged truth.

    .venv/bin/python campaigns/tricopter_faults.py runs/tricopter-faults [--json out.json]

Per case (each run's log and resolved scenario): the mean Euclidean error against the
time-based reference (the bench's `mean_euclidean_m`) and against the closest point of the
path (paper 001 Remark 4), the mean |z error|, and for the NMHE the estimate errors against
the truth: the mass from the scenario's m_empty + payload events, the forces from the FMU's
true wind force logged with the state (fdist_n, fdist_e in NED; the NMHE's frame is z-up,
so F_xDist = fdist_n, F_yDist = -fdist_e). `final` is the mean over the last 2 s, `mean` the
mean |error| after the first 2 s (five estimator windows), `on bound` the share of samples
after 2 s with an estimate on its bound (1.35 <= m <= 2.0 kg, |F| <= 4 N, Eq. 19).
The estimate `diverged` when it ends on a bound or more than 0.1 kg / 0.5 N off the truth;
the vehicle is `lost` from the last time it was within 1 m of its reference point, if it
never comes back.

A second table says whether a run ran out of actuator: the share of the flight (from the
first command on; before it the rotors idle) with the FMU's mixer saturation flag set
(`sat`: a rotor speed or the tilt command clipped; logged by the campaign's binding,
fmus/tricopter/binding_faults.toml) and when it was first set; and from the fault's start
(a motor event or a dropout; 0 for the link's delay and loss) until the vehicle is lost:
the largest rotor speed the mixer asked for over its limit (`rotor_util`), the share of
samples with the NMPC's roll command on its 20 deg bound, and the largest |roll command -
roll|, the attitude the autopilot did not follow.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from controllers.tricopter.nmhe import NmheSettings
from controllers.tricopter.nmpc import NmpcSettings
from testbench.log.reader import read_log

sys.path.insert(0, str(Path(__file__).parent))
from tricopter_table2 import _load, _truth, case_row  # noqa: E402

SETTLE_S = 2.0  # skip the estimator's start-up (its window is 0.4 s)
FINAL_S = 2.0
DIVERGED = {"m": 0.1, "fx": 0.5, "fy": 0.5}  # kg, N, N
LOST_M = 1.0  # the vehicle is lost once it is this far from the reference point


def _series(run: Path) -> dict[str, np.ndarray]:
    """Per controller sample: t, the estimates, and the true force of that sample's state."""
    est: dict[str, dict[float, float]] = {"m_hat": {}, "fx_hat": {}, "fy_hat": {}}
    force: dict[float, tuple[float, float]] = {}
    for m in read_log(run / "log.mcap", topics=["/plant/state", "/controller/telemetry"]):
        d = m.data
        if m.topic == "/plant/state":
            s = d["signals"]
            force[round(d["t"], 6)] = (s.get("fdist_n", np.nan), s.get("fdist_e", np.nan))
        elif d["name"] in est:
            est[d["name"]][round(d["sample_t"], 6)] = d["value"]
    t = np.array(sorted(est["m_hat"]))
    out = {"t": t}
    out.update({k: np.array([v.get(k2, np.nan) for k2 in t]) for k, v in est.items()})
    f = np.array([force.get(k, (np.nan, np.nan)) for k in t]).reshape(-1, 2)
    out["fx_true"], out["fy_true"] = f[:, 0], -f[:, 1]
    return out


def _mass_truth(run: Path, t: np.ndarray) -> np.ndarray:
    m0, drops, _ = _truth(run)
    truth = np.full(len(t), m0)
    for td, m in drops:
        truth[t >= td] = m
    return truth


def estimates(run: Path) -> dict:
    """Final and mean error of m, F_xDist, F_yDist against truth, time on bounds, divergence."""
    s = _series(run)
    if not len(s["t"]):
        return {}
    nm = NmheSettings()
    late = s["t"] >= SETTLE_S
    final = s["t"] >= s["t"][-1] - FINAL_S
    truth = {"m": _mass_truth(run, s["t"]), "fx": s["fx_true"], "fy": s["fy_true"]}
    hat = {"m": s["m_hat"], "fx": s["fx_hat"], "fy": s["fy_hat"]}
    bound = {"m": lambda v: np.isclose(v, nm.m_bounds[0], atol=1e-4)
             | np.isclose(v, nm.m_bounds[1], atol=1e-4),
             "fx": lambda v: np.isclose(np.abs(v), nm.f_max, atol=1e-4),
             "fy": lambda v: np.isclose(np.abs(v), nm.f_max, atol=1e-4)}
    res: dict = {}
    for k in ("m", "fx", "fy"):
        err = hat[k] - truth[k]
        on = bound[k](hat[k])
        fin = float(np.nanmean(err[final]))
        res[k] = {"final_est": float(np.nanmean(hat[k][final])),
                  "final_true": float(np.nanmean(truth[k][final])),
                  "final_err": fin, "mean_abs_err": float(np.nanmean(np.abs(err[late]))),
                  "on_bound": float(np.mean(on[late])),
                  "diverged": bool(on[final].any() or not np.isfinite(fin)
                                   or abs(fin) > DIVERGED[k])}
    return res


def fault_start(run: Path) -> float:
    """When the case's fault begins: a motor's efficiency event or a sensor dropout (from
    the scenario the run flew); 0 for a fault of the whole run (the link's delay, loss)."""
    result = json.loads((run / "result.json").read_text())
    scen = tomllib.loads(Path(result["scenario_path"]).read_text())
    times = [float(e["t"]) for e in scen.get("events", [])
             if str(e.get("signal", "")).startswith("parameters.motor_eff_")]
    times += [float(f["start"]) for f in scen.get("sensor_faults", []) if "start" in f]
    return min(times, default=0.0)


def authority(run: Path, lost_at: float | None, fault_s: float = 0.0) -> dict:
    """Mixer saturation, rotor headroom and roll tracking of one run: the flag from the first
    command on (before it the rotors idle), the rest from `fault_s` until `lost_at`."""
    t, sat, util, phi, roll = [], [], [], [], []
    cmd, first = math.nan, math.inf
    for m in read_log(run / "log.mcap", topics=["/plant/state", "/plant/inputs"]):
        s = m.data["signals"]
        if m.topic == "/plant/inputs":
            cmd = s.get("roll", cmd)  # the roll command in effect from this time on
            first = min(first, m.data["t"])
            continue
        t.append(m.data["t"])
        sat.append(s.get("sat", math.nan))
        util.append(s.get("rotor_util", math.nan))
        phi.append(s["phi"])
        roll.append(cmd)
    ta, sa, ua, ra = np.array(t), np.array(sat), np.array(util), np.array(roll)
    flying = ta > first
    end = lost_at if lost_at is not None else math.inf
    win = (ta >= max(fault_s, first)) & (ta < end)
    on = np.abs(ra) >= NmpcSettings().tilt_max - 1e-6
    err = np.degrees(np.abs(ra - np.array(phi)))
    logged = bool(flying.any()) and bool(np.all(np.isfinite(sa[flying])))
    hit = np.flatnonzero(flying & (sa > 0.5)) if logged else np.array([], int)
    return {"fault_s": fault_s, "sat_logged": logged,
            "sat_frac": float(np.mean(sa[flying] > 0.5)) if logged else None,
            "first_sat_s": float(ta[hit[0]]) if len(hit) else None,
            "rotor_util_max": float(np.max(ua[win])) if logged and win.any() else None,
            "roll_on_bound_frac": float(np.mean(on[win])) if win.any() else None,
            "roll_err_max_deg": float(np.nanmax(err[win])) if win.any() else None}


def rows(out: Path) -> dict[str, dict]:
    res = {}
    for result in sorted(out.glob("**/result.json")):
        run = result.parent
        r = json.loads(result.read_text())
        with warnings.catch_warnings():  # table 2's per-drop mass windows past a cut run
            warnings.simplefilter("ignore", RuntimeWarning)
            row = case_row(run)
        d = _load(run)
        far = np.linalg.norm(d["pos"] - d["ref"], axis=1) > LOST_M
        back = np.flatnonzero(~far)  # lost: from the last sample within 1 m on, never back
        row["lost_at_s"] = (None if not far[-1] else
                            float(d["t"][back[-1] + 1 if len(back) else 0]))
        row["verdict"] = r["verdict"]
        row["sim_s"] = r["sim_s"]
        row["wall_s"] = r["wall_s"]
        row["authority"] = authority(run, row["lost_at_s"], fault_start(run))
        if run.name.endswith("nmhe"):
            row["estimates"] = estimates(run)
        res[run.name] = row
    return res


def _est_cell(e: dict, k: str, fmt: str) -> str:
    if not e or k not in e:
        return "-"
    x = e[k]
    tag = " **diverged**" if x["diverged"] else ""
    bound = f", {100 * x['on_bound']:.0f} % on bound" if x["on_bound"] > 0 else ""
    return (f"{x['final_est']:{fmt}}/{x['final_true']:{fmt}} (mean err "
            f"{x['mean_abs_err']:{fmt}}{bound}){tag}")


def _err(row: dict) -> str:
    lost = "" if row["lost_at_s"] is None else f" (lost at {row['lost_at_s']:.1f} s)"
    return f"{row['mean_euclid_cm']:.1f}{lost}"


def _pairs(r: dict[str, dict]) -> Iterator[tuple[str, str, dict, dict]]:
    """(case, fault, NMPC row, NMHE row) in the campaign's order, where both ran."""
    for key in dict.fromkeys(k.rsplit("-", 1)[0] for k in r):
        a, b = r.get(f"{key}-nmpc"), r.get(f"{key}-nmhe")
        if a is not None and b is not None:
            case, fault = key.split("-", 1)
            yield case, fault, a, b


def table(r: dict[str, dict]) -> str:
    lines = ["| case | fault | Eucl. time NMPC / NMHE | Eucl. closest NMPC / NMHE | abs z NMPC / "
             "NMHE | mass final est/true, kg | F_xDist final est/true, N | "
             "F_yDist final est/true, N |", "|---|---|---|---|---|---|---|---|"]
    for case, fault, a, b in _pairs(r):
        e = b.get("estimates", {})
        forces = [_est_cell(e, k, ".2f") for k in ("fx", "fy")]
        if e and all(abs(e[k]["final_est"]) < 1e-9 for k in ("fx", "fy")):
            forces = ["fixed at 0", "fixed at 0"]  # --estimate m: the NMHE learns m only
        lines.append(
            f"| {case} | {fault} | {_err(a)} / {_err(b)} | "
            f"{a['mean_closest_cm']:.1f} / {b['mean_closest_cm']:.1f} | "
            f"{a['mean_abs_z_cm']:.2f} / {b['mean_abs_z_cm']:.2f} | {_est_cell(e, 'm', '.3f')} | "
            f"{forces[0]} | {forces[1]} |")
    return "\n".join(lines)


def _auth_cells(row: dict) -> list[str]:
    a = row["authority"]
    if a["sat_logged"]:
        sat = f"{100 * a['sat_frac']:.1f}" + (
            f" (from {a['first_sat_s']:.1f} s)" if a["first_sat_s"] is not None else "")
        util = f"{a['rotor_util_max']:.2f}" if a["rotor_util_max"] is not None else "-"
    else:
        sat = util = "not logged"
    bound, err = a["roll_on_bound_frac"], a["roll_err_max_deg"]
    return [sat, util, "-" if bound is None else f"{100 * bound:.0f}",
            "-" if err is None else f"{err:.1f}"]


def authority_table(r: dict[str, dict]) -> str:
    """Per case, NMPC / NMHE: did it run out of rotor speed, tilt, or roll? (see the top)."""
    lines = ["| case | fault | mixer saturated, % of the flight (first at), NMPC / NMHE | "
             "largest rotor speed asked / limit | roll command on the 20 deg bound, % | "
             "largest roll error, deg |", "|---|---|---|---|---|---|"]
    for case, fault, a, b in _pairs(r):
        cells = [f"{x} / {y}" for x, y in zip(_auth_cells(a), _auth_cells(b), strict=True)]
        lines.append(f"| {case} | {fault} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="the campaign's --out folder")
    ap.add_argument("--json", type=Path, help="also write the rows as JSON")
    args = ap.parse_args(argv)
    if not any(args.out.glob("**/result.json")):
        print(f"tricopter_faults: {args.out}: no runs (no */result.json; expected the --out "
              "folder of `hilbench campaign`)", file=sys.stderr)
        return 2
    r = rows(args.out)
    if args.json:
        args.json.write_text(json.dumps(r, indent=2))
    print(table(r))
    print()
    print(authority_table(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
