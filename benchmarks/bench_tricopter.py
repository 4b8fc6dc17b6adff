"""Solve times of the tricopter NMPC (N = 30) and NMHE (M = 40), RTI against IPOPT on the
same problems, and the lockstep real-time factor of a 60 s run with both at 100 Hz; and
the field robot's NMPC + NMHE section (`run_field_robot`, below).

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
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from benchmarks.bench_loop import _case_summary, _run, rtf_windows, scenario_copy, target
from controllers.field_robot.control import FieldNMHE, FieldNMPC
from controllers.field_robot.path import NearestPointReference, field_path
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


@contextmanager
def _plant(name: str) -> Iterator[tuple[FMU2Slave, dict[str, int]]]:
    """The plant's FMU (FMI 2.0) instantiated and initialised in-process, with its value
    references by name; terminated and freed however the flight ends."""
    fmu = ensure_fmu(name, 2)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    with tempfile.TemporaryDirectory(prefix=f"hilbench-{name}-") as tmp:
        plant = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), tmp),
                          modelIdentifier=md.coSimulation.modelIdentifier, instanceName="b")
        plant.instantiate()
        plant.setupExperiment(startTime=0.0)
        plant.enterInitializationMode()
        plant.exitInitializationMode()
        try:
            yield plant, vr
        finally:
            plant.terminate()
            plant.freeInstance()


def fly(n_samples: int, h: float = 0.01) -> dict:
    """The RTI NMPC + NMHE against the FMU; the recorded problems and the RTI times."""
    params = load_params()
    with _plant("tricopter") as (plant, vr):
        return _loop(plant, vr, params, n_samples, h)


def _loop(plant: FMU2Slave, vr: dict, params: dict, n_samples: int, h: float) -> dict:
    nmpc = TricopterNMPC(NmpcSettings(dt=h), params, reference("payload_drop"))
    nmhe = TricopterNMHE(NmheSettings(dt=h, estimate_forces=False), params)
    for ocp in (nmpc.ocp, nmhe.ocp):  # time the generated C, not CasADi's evaluation
        ocp.wait_compiled()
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


# ---------------------------------------------------------------- the field robot
# Solve times of the field robot's NMPC (N = 15) + NMHE (M = 20) together, the default RTI
# (one compiled KKT solve with a warm-started active set, `controllers/common/rti.py`), the
# same RTI with every QP on HPIPM (the previous step), and IPOPT on the same problems, all in
# one run.
#
# The RTI pair drives the field robot FMU in-process (fmpy, 0.05 s steps, 0.2 s samples, the
# paper-004 path across the low-traction patch); every sample's NMHE input (measurement,
# previous command) and NMPC problem (estimate) is recorded, then the HPIPM and IPOPT
# variants solve the same problems (the NMHE fed the same measurement stream). Target: the
# two together p99 <= 1 ms (paper: 0.38 + 0.21 ms on a Raspberry Pi 3 with ACADO). Judged on
# the wall clock; the thread CPU time beside it leaves out preemption by other processes
# (the machine is shared: the load average is recorded). The cold first solves are left out.

FR_P99_MS = 1.0
FR_DT, FR_STEP = 0.2, 0.05
FR_SKIP = 25  # the NMHE's window fills for M + 1 samples; then the first solves are cold


def _fr_stats(ms: list[float]) -> dict[str, float]:
    return _stats(ms[FR_SKIP:])


def _timed_pair(nmhe: FieldNMHE, nmpc: FieldNMPC, z: np.ndarray, r: float,
                est: np.ndarray | None = None) -> tuple[np.ndarray, dict, float, dict,
                                                        float, float]:
    """One sample of the pair, timed as one: the NMHE on (z, r), then the NMPC on ``est`` (a
    recorded estimate, for a replay) or on the NMHE's own. Returns xi, the NMHE's info, the
    command, the NMPC's info, wall ms and thread-CPU ms (the CPU leaves out preemption)."""
    t0, c0 = time.perf_counter(), time.thread_time()
    xi, ie = nmhe.make_step(z, r)
    e = xi if est is None else est
    r_new, info = nmpc.make_step(e[:3], e[3:])
    wall, cpu = 1e3 * (time.perf_counter() - t0), 1e3 * (time.thread_time() - c0)
    return xi, ie, r_new, info, wall, cpu


def fly_field_robot(n_samples: int) -> dict:
    """The default RTI pair against the FMU: the recorded problems and the times."""
    with _plant("field_robot") as (plant, vr):
        return _field_loop(plant, vr, n_samples)


def _field_loop(plant: FMU2Slave, vr: dict, n_samples: int) -> dict:
    nmpc, nmhe = FieldNMPC(NearestPointReference(field_path())), FieldNMHE()
    for ocp in (nmpc.ocp, nmhe.ocp):  # time the generated C, not CasADi's evaluation
        ocp.wait_compiled()
    if nmhe.ocp._red_fun is not None:  # and the states-only steps' C
        nmhe.ocp._red_fun.wait()
    rec: dict = {"mhe_in": [], "mpc_in": [], "wall": [], "cpu": [], "status": [],
                 "mhe_solves": [], "mhe_steps": []}
    r, t = 0.0, 0.0
    for k in range(n_samples):
        z = np.array(plant.getReal([vr["x_m"], vr["y_m"], vr["v_m"], vr["r_m"]]))
        solves, reduced = nmhe.ocp.kkt_solves, nmhe.ocp.reduced_solves
        xi, ie, r_new, info, wall, cpu = _timed_pair(nmhe, nmpc, z, r)
        rec["mhe_solves"].append(nmhe.ocp.kkt_solves - solves)
        rec["mhe_steps"].append(rec["mhe_solves"][-1] + nmhe.ocp.reduced_solves - reduced)
        rec["wall"].append(wall)
        rec["cpu"].append(cpu)
        rec["mhe_in"].append((z, r))
        rec["mpc_in"].append(xi.copy())
        rec["status"] += [info["status"], ie["status"]]
        r = r_new
        plant.setReal([vr["r_cmd"]], [r])
        for _ in range(round(FR_DT / FR_STEP)):
            plant.doStep(currentCommunicationPoint=t, communicationStepSize=FR_STEP)
            t += FR_STEP
        if k == n_samples - 1:
            rec["steps"] = {"nmpc": dict(nmpc.ocp.steps), "nmhe": dict(nmhe.ocp.steps)}
            rec["estimate_end"] = xi[3:].tolist()
    return rec


def _by_solves(solves: list[int], cpu: list[float]) -> dict[str, dict[str, float]]:
    """Samples and their median CPU ms by the NMHE's KKT solves (or active-set steps) in
    them: the tail is the samples of several steps (kappa's random walk meeting its bound),
    the steps after the first taken on the states-only system (rti.py ``reduced``) and
    the settled active set solved once more on the KKT system."""
    s, c = np.asarray(solves[FR_SKIP:]), np.asarray(cpu[FR_SKIP:])
    return {str(k): {"samples": int(np.sum(s == k)), "cpu_p50_ms": float(np.median(c[s == k]))}
            for k in np.unique(s)}


def replay_field_robot(rec: dict, n: int, solver: str, qp: str) -> dict:
    """The same NMHE stream and the NMPC on each recorded estimate, with another solver."""
    nmpc = FieldNMPC(NearestPointReference(field_path()), solver=solver, qp=qp)
    nmhe = FieldNMHE(solver=solver, qp=qp)
    wall, cpu, bad = [], [], 0
    for k in range(min(n, len(rec["mhe_in"]))):
        z, r = rec["mhe_in"][k]
        _, _, _, info, w, c = _timed_pair(nmhe, nmpc, z, r, rec["mpc_in"][k])
        wall.append(w)
        cpu.append(c)
        bad += info["status"] not in ("success", "Solve_Succeeded")
    return {"wall": _fr_stats(wall), "cpu": _fr_stats(cpu), "failures": bad}


def run_field_robot(n_samples: int = 500, n_ipopt: int = 500) -> dict:
    """The field robot section: the three side by side and the target."""
    rec = fly_field_robot(n_samples)
    out: dict = {"N": 15, "M": 20, "period_s": FR_DT, "n_samples": n_samples,
                 "rti_kkt": {"wall": _fr_stats(rec["wall"]), "cpu": _fr_stats(rec["cpu"])},
                 "qp_steps": rec["steps"], "estimate_end_v_alpha_kappa": rec["estimate_end"],
                 "rti_failures": int(sum(s not in ("success", "filling")
                                         for s in rec["status"])),
                 "paper_raspberry_pi3_ms": {"nmpc": 0.38, "nmhe": 0.21}}
    out["nmhe_kkt_solves"] = _by_solves(rec["mhe_solves"], rec["cpu"])
    out["nmhe_active_set_steps"] = _by_solves(rec["mhe_steps"], rec["cpu"])
    out["rti_hpipm"] = replay_field_robot(rec, n_samples, "rti", "hpipm")
    out["ipopt"] = replay_field_robot(rec, n_ipopt, "ipopt", "hpipm")
    out["load_average_1min"], out["cpus"] = os.getloadavg()[0], os.cpu_count()
    p99, cpu99 = out["rti_kkt"]["wall"]["p99_ms"], out["rti_kkt"]["cpu"]["p99_ms"]
    out["ratios_p99"] = {"hpipm_over_kkt": out["rti_hpipm"]["wall"]["p99_ms"] / p99,
                         "ipopt_over_kkt": out["ipopt"]["wall"]["p99_ms"] / p99}
    out["targets"] = {
        "nmpc_nmhe_p99_ms": {"value": p99, "target": FR_P99_MS, "met": p99 <= FR_P99_MS},
        "nmpc_nmhe_cpu_p99_ms": {"value": cpu99, "target": FR_P99_MS, "met": cpu99 <= FR_P99_MS},
    }
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
