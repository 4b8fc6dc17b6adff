"""Paper 001 Table 2 (and paper 004's delivery) from a tricopter campaign's run logs.

    .venv/bin/python campaigns/tricopter_table2.py runs/tricopter-table2 [--json out.json]

Per case: the mean Euclidean error against the time-based reference (the bench's
`mean_euclidean_m`) and against the closest point of the whole path (the paper's Remark 4),
the mean |z| error, and for the NMHE the estimated mass against the truth (the mean over
the last 2 s before each drop and before the end, where the truth is constant). The truth
is the scenario's m_empty + payload and its payload events.
"""

from __future__ import annotations

import json
import sys
import tomllib
from pathlib import Path

import numpy as np
from table_cli import case_dirs, table_main

from testbench.log.reader import read_log

PAPER = {  # cm: Euclidean NMPC, NMPC-NMHE; z NMPC, NMPC-NMHE (paper 001 Table 2, 004 Sec. 4)
    "case1": (17.57, 15.93, 5.61, 0.8), "case2": (18.52, 13.80, 10.91, 4.59),
    "case3a": (20.78, 15.15, None, None), "case3b": (17.70, 10.47, None, None),
    "delivery": (20.64, 16.18, None, None),
}


def _load(run: Path) -> dict:
    state: dict[float, tuple] = {}
    refs: dict[float, dict[str, float]] = {}
    m_hat: dict[float, float] = {}
    for m in read_log(run / "log.mcap", topics=["/plant/state", "/controller/telemetry"]):
        d = m.data
        if m.topic == "/plant/state":
            s = d["signals"]
            state[round(d["t"], 6)] = (s["x"], s["y"], s["z"])
        elif d["name"] in ("ref_x", "ref_y", "ref_z"):
            refs.setdefault(round(d["sample_t"], 6), {})[d["name"]] = d["value"]
        elif d["name"] == "m_hat":
            m_hat[round(d["sample_t"], 6)] = d["value"]
    ts = sorted(t for t in refs if t in state and len(refs[t]) == 3)
    pos = np.array([state[t] for t in ts])
    ref = np.array([[refs[t]["ref_x"], refs[t]["ref_y"], refs[t]["ref_z"]] for t in ts])
    return {"t": np.array(ts), "pos": pos, "ref": ref, "m_hat": m_hat}


def _truth(run: Path) -> tuple[float, list[tuple[float, float]], float]:
    result = json.loads((run / "result.json").read_text())
    scen = tomllib.loads(Path(result["scenario_path"]).read_text())
    par = scen["plant"].get("parameters", {})
    m_empty = float(par.get("m_empty", 1.442))
    payload = float(par.get("payload", 0.457))
    drops = [(float(e["t"]), float(e["value"])) for e in scen.get("events", [])
             if e["signal"] == "parameters.payload"]
    return m_empty + payload, [(t, m_empty + v) for t, v in drops], float(result["sim_s"])


def closest_point(pos: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Distance of each position to the nearest reference point of the whole run."""
    out = np.empty(len(pos))
    for i in range(0, len(pos), 500):
        d = np.linalg.norm(pos[i:i + 500, None, :] - ref[None, :, :], axis=2)
        out[i:i + 500] = d.min(axis=1)
    return out


def case_row(run: Path) -> dict:
    d = _load(run)
    err = d["pos"] - d["ref"]
    row: dict = {"mean_euclid_cm": 100 * float(np.mean(np.linalg.norm(err, axis=1))),
           "mean_closest_cm": 100 * float(np.mean(closest_point(d["pos"], d["ref"]))),
           "mean_abs_z_cm": 100 * float(np.mean(np.abs(err[:, 2])))}
    if d["m_hat"]:
        m0, drops, end = _truth(run)
        bounds = [t for t, _ in drops] + [end]
        truths = [m0] + [m for _, m in drops]
        mt = np.array(sorted(d["m_hat"].items()))
        row["mass"] = [{"until_s": b, "true_kg": mtrue,
                        "est_kg": float(np.mean(mt[(mt[:, 0] >= b - 2.0) & (mt[:, 0] < b), 1]))}
                       for b, mtrue in zip(bounds, truths, strict=True)]
    return row


def table(rows: dict[str, dict]) -> str:
    lines = ["| case | Euclid. NMPC | Euclid. NMHE | closest NMPC | closest NMHE | paper Euclid. "
             "NMPC -> NMHE | abs z NMPC | abs z NMHE | paper z | mass est. / true (kg) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    cases = sorted({k.rsplit("-", 1)[0] for k in rows})
    for case in cases:
        a, b = rows.get(f"{case}-nmpc"), rows.get(f"{case}-nmhe")
        if a is None or b is None:
            continue
        paper = PAPER.get(case, ("n.a.", "n.a.", None, None))
        pz = f"{paper[2]} -> {paper[3]}" if paper[2] is not None else "n.a."
        mass = " ".join(f"{m['est_kg']:.3f}/{m['true_kg']:.3f}" for m in b.get("mass", []))
        lines.append(f"| {case} | {a['mean_euclid_cm']:.2f} | {b['mean_euclid_cm']:.2f} | "
                     f"{a['mean_closest_cm']:.2f} | {b['mean_closest_cm']:.2f} | "
                     f"{paper[0]} -> {paper[1]} | {a['mean_abs_z_cm']:.2f} | "
                     f"{b['mean_abs_z_cm']:.2f} | {pz} | {mass} |")
    return "\n".join(lines)


def rows(out: Path) -> dict[str, dict]:
    return {name: case_row(run) for name, run in case_dirs(out).items()}


def _missing(out: Path) -> str | None:
    return None if case_dirs(out) else f"{out}: no runs (no */result.json)"


def main(argv: list[str] | None = None) -> int:
    return table_main(__doc__, rows, table, _missing, argv, json_indent=1)


if __name__ == "__main__":
    sys.exit(main())
