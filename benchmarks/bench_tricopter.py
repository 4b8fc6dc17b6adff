"""Solve times of the tricopter NMPC (N = 30) and NMHE (M = 40), RTI against IPOPT on the
same problems, and the lockstep real-time factor of a 60 s run with both at 100 Hz.

The RTI pair flies the payload-drop case against the FMU in-process (fmpy, 10 ms steps, the
drops of paper 001); every sample's NMPC problem (time, state, rates, estimate) and NMHE
input (measurement, attitude, previous thrust) is recorded. IPOPT then solves the same
NMPC problems (warm started from its own shifted solution) and an IPOPT NMHE is fed the
same measurement stream. Only the solves are timed; the cold first samples are left out.
Targets: NMPC RTI p99 <= 2 ms, NMHE RTI p99 <= 3 ms (paper, Raspberry Pi 3 with ACADO:
4.4 ms and 6-7 ms on average), judged on the wall-clock solve time; the thread CPU time
beside it leaves out preemption by other processes (the machine is shared: the load
average is recorded). Lockstep real-time factor >= 1.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from benchmarks.bench_loop import _case_summary, _run, rtf_windows, scenario_copy, target
from controllers.tricopter.model import load_params, to_paper
from controllers.tricopter.nmhe import NmheSettings, TricopterNMHE
from controllers.tricopter.nmpc import NmpcSettings, TricopterNMPC
from controllers.tricopter.references import reference
from fmus.build import ensure_fmu

ROOT = Path(__file__).parents[1]
SCENARIO = ROOT / "scenarios" / "tricopter" / "payload_drop_nmhe.toml"
NAMES = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
DROPS = ((12.0, 0.371), (18.0, 0.257), (24.0, 0.143), (30.0, 0.0))
NMPC_P99_MS, NMHE_P99_MS, MIN_RTF = 2.0, 3.0, 1.0


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms, float)
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(np.max(a)), "n": int(len(a))}


def fly(n_samples: int, h: float = 0.01) -> dict:
    """The RTI NMPC + NMHE against the FMU; the recorded problems and the RTI times."""
    params = load_params()
    fmu = ensure_fmu("tricopter", 2)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    with tempfile.TemporaryDirectory(prefix="hilbench-tri-") as tmp:
        plant = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), tmp),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="b")
        plant.instantiate()
        plant.setupExperiment(startTime=0.0)
        plant.enterInitializationMode()
        plant.exitInitializationMode()
        try:
            return _loop(plant, vr, params, n_samples, h)
        finally:
            plant.terminate()
            plant.freeInstance()


def _loop(plant: FMU2Slave, vr: dict, params: dict, n_samples: int, h: float) -> dict:
    nmpc = TricopterNMPC(NmpcSettings(dt=h), params, reference("payload_drop"))
    nmhe = TricopterNMHE(NmheSettings(dt=h, estimate_forces=False), params)
    rec: dict = {"nmpc": [], "nmhe": [], "nmpc_ms": [], "nmhe_ms": [], "status": [],
                 "nmpc_cpu_ms": [], "nmhe_cpu_ms": []}
    thrust_prev = None
    for k in range(n_samples):
        t = k * h
        for td, payload in DROPS:
            if abs(t - td) < 1e-9:
                plant.setReal([vr["payload"]], [payload])
        s = to_paper(dict(zip(NAMES, plant.getReal([vr[f"{n}_m"] for n in NAMES]),
                              strict=True)))
        x = np.array([s[n] for n in ("x", "y", "z", "u", "v", "w")])
        rates = np.array([s["p"], s["q"], s["r"]])
        known = np.array([s["phi"], s["theta"], *rates])
        rec["nmhe"].append((x[3:], known, thrust_prev))
        est, ie = nmhe.make_step(x[3:], known, thrust_prev)
        rec["nmpc"].append((t, x, rates, est))
        u, info = nmpc.make_step(t, x, rates, est)
        thrust_prev = float(u[3])
        if ie["status"] != "filling":
            rec["nmhe_ms"].append(ie["solve_ms"])
            rec["nmhe_cpu_ms"].append(ie["solve_cpu_ms"])
        rec["nmpc_ms"].append(info["solve_ms"])
        rec["nmpc_cpu_ms"].append(info["solve_cpu_ms"])
        rec["status"].append(info["status"])
        plant.setReal([vr["phi_sp"], vr["theta_sp"], vr["psi_sp"], vr["thrust_sp"]],
                      [u[0], -u[1], -u[2], u[3] / params["thrust_max"]])
        plant.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    rec["m_hat_end"] = float(est[0])
    return rec


def ipopt(rec: dict, n: int, h: float = 0.01) -> dict:
    """IPOPT on the first n recorded NMPC problems and the same NMHE stream."""
    params = load_params()
    nmpc = TricopterNMPC(NmpcSettings(dt=h, solver="ipopt"), params, reference("payload_drop"))
    nmhe = TricopterNMHE(NmheSettings(dt=h, estimate_forces=False, solver="ipopt"), params)
    mpc_ms, mhe_ms, bad = [], [], 0
    for k in range(min(n, len(rec["nmpc"]))):
        _, info = nmpc.make_step(*rec["nmpc"][k])
        mpc_ms.append(info["solve_ms"])
        bad += info["status"] != "Solve_Succeeded"
        _, ie = nmhe.make_step(*rec["nmhe"][k])
        if ie["status"] != "filling":
            mhe_ms.append(ie["solve_ms"])
    return {"nmpc": _stats(mpc_ms[1:]), "nmhe": _stats(mhe_ms[1:]), "nmpc_failures": bad}


def lockstep(duration: float) -> dict:
    """The payload-drop NMPC-NMHE scenario in lockstep over MAVLink (two processes)."""
    with tempfile.TemporaryDirectory(prefix="hilbench-bench-") as tmp:
        path = scenario_copy(SCENARIO, Path(tmp), clock="lockstep", duration=duration)
        result, total = _run(path, Path(tmp) / "run")
        out = _case_summary(result, total)
        out["rtf_windows"] = rtf_windows(Path(result["log"]), min(10.0, duration / 2))
    return out


def run(n_samples: int = 3600, n_ipopt: int = 600, duration: float = 60.0) -> dict:
    """All three numbers with their targets."""
    rec = fly(n_samples)
    out: dict = {"N": 30, "M": 40, "period_s": 0.01, "n_samples": n_samples,
                 "nmpc_rti": _stats(rec["nmpc_ms"][1:]), "nmhe_rti": _stats(rec["nmhe_ms"][1:]),
                 "nmpc_rti_cpu": _stats(rec["nmpc_cpu_ms"][1:]),
                 "nmhe_rti_cpu": _stats(rec["nmhe_cpu_ms"][1:]),
                 "load_average_1min": os.getloadavg()[0], "cpus": os.cpu_count(),
                 "rti_failures": int(sum(s != "success" for s in rec["status"])),
                 "m_hat_end_kg": rec["m_hat_end"], "m_true_end_kg": load_params()["m_empty"],
                 "paper_raspberry_pi3_mean_ms": {"nmpc": 4.4, "nmhe": "6-7"}}
    ip = ipopt(rec, n_ipopt)
    out["nmpc_ipopt"], out["nmhe_ipopt"] = ip["nmpc"], ip["nmhe"]
    out["ipopt_failures"] = ip["nmpc_failures"]
    out["ipopt_over_rti_p99"] = {
        "nmpc": ip["nmpc"]["p99_ms"] / out["nmpc_rti"]["p99_ms"],
        "nmhe": ip["nmhe"]["p99_ms"] / out["nmhe_rti"]["p99_ms"]}
    ls = out["lockstep_60s"] = lockstep(duration)
    p_mpc, p_mhe = out["nmpc_rti"]["p99_ms"], out["nmhe_rti"]["p99_ms"]
    c_mpc, c_mhe = out["nmpc_rti_cpu"]["p99_ms"], out["nmhe_rti_cpu"]["p99_ms"]
    out["targets"] = {
        "nmpc_rti_p99_ms": target(p_mpc, NMPC_P99_MS, p_mpc <= NMPC_P99_MS),
        "nmhe_rti_p99_ms": target(p_mhe, NMHE_P99_MS, p_mhe <= NMHE_P99_MS),
        "nmpc_rti_cpu_p99_ms": target(c_mpc, NMPC_P99_MS, c_mpc <= NMPC_P99_MS),
        "nmhe_rti_cpu_p99_ms": target(c_mhe, NMHE_P99_MS, c_mhe <= NMHE_P99_MS),
        "lockstep_realtime_factor": target(ls["realtime_factor"], MIN_RTF,
                                           ls["realtime_factor"] >= MIN_RTF),
    }
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
