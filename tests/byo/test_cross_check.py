"""Cross-checks: the same FMU and the same input sequence through hil and through another
importer give the same outputs.

- FMI 2.0 CS (PythonFMU boat, and the built-in hovercraft): libcosimpy in a subprocess (it
  crashes on FMI 3.0 FMUs), tolerance 1e-12 (same FMU, same steps: only round-off differs).
- FMI 3.0 ME (CasADi boat): fmpy's own `simulate_fmu` with CVode, tolerance 1e-6 (two CVode
  runs with different step histories at rtol 1e-10).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.binding import load_binding
from hil.fmu.plant import FmuPlant
from tests.byo.conftest import BOAT_STATES, boat_binding, need

DRIVER = Path(__file__).parents[1] / "fmus" / "libcosim_driver.py"
STEP = 0.05
N = 60


def inputs(n: int = N) -> list[tuple[float, float]]:
    """A deterministic piecewise-constant (tau_u, tau_r) sequence, changing every 10 steps."""
    rng = np.random.default_rng(7)
    levels = rng.uniform(-1.0, 1.0, size=(n // 10 + 1, 2)) * [1.5, 2.0]
    return [tuple(levels[k // 10]) for k in range(n)]


def run_hil(plant: FmuPlant, seq, start: dict | None = None) -> np.ndarray:
    tau_u, tau_r = plant.binding.actuators["tau_u"], plant.binding.actuators["tau_r"]
    rows = []
    with plant:
        plant.setup(start or {})
        for k, (a, b) in enumerate(seq):
            plant.set_actuators({tau_u: a, tau_r: b})
            plant.do_step(k * STEP, STEP)
            s = plant.read_state()
            rows.append([s[n] for n in BOAT_STATES])
    return np.array(rows)


def run_libcosim(tmp_path: Path, fmu: Path, seq, initial: dict[str, float]) -> np.ndarray:
    from fmpy import read_model_description

    vr = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
    cfg = {"fmu": str(fmu), "step_size": STEP, "out": str(tmp_path / "rows.json"),
           "initial": [[vr[k], v] for k, v in initial.items()],
           "input_vrs": [vr["tau_u"], vr["tau_r"]],
           "output_vrs": [vr[n] for n in BOAT_STATES], "inputs": [list(r) for r in seq]}
    (tmp_path / "cfg.json").write_text(json.dumps(cfg))
    done = subprocess.run([sys.executable, str(DRIVER), str(tmp_path / "cfg.json")],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, f"libcosim driver failed:\n{done.stderr[-3000:]}"
    return np.array(json.loads((tmp_path / "rows.json").read_text()))


def test_third_party_fmi2_cs_matches_libcosim(tmp_path, byo_fmus) -> None:
    pytest.importorskip("libcosimpy")
    fmu = need(byo_fmus, "boat2")
    binding = load_binding(boat_binding(tmp_path / "b.toml", fmu, fmi_version=2))
    seq = inputs()
    ours = run_hil(FmuPlant(fmu, binding), seq, {"m": 2.75})
    theirs = run_libcosim(tmp_path, fmu, seq, {"m": 2.75})
    assert ours.shape == theirs.shape == (N, 6)
    assert np.abs(ours[-1, :2]).max() > 0.1  # it moved
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)


def test_builtin_hovercraft_matches_libcosim(tmp_path) -> None:
    pytest.importorskip("libcosimpy")
    from fmus.build import ensure_fmu

    root = Path(__file__).parents[2]
    binding = load_binding(root / "fmus" / "hovercraft" / "binding.toml")
    fmu = ensure_fmu("hovercraft", 2)
    seq = inputs()
    start = {"uncertainty": 0.1, "wind_on": 1.0, "wave_on": 1.0}
    ours = run_hil(FmuPlant(fmu, binding), seq, start)
    theirs = run_libcosim(tmp_path, fmu, seq, start)
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)


def test_fmi3_me_matches_fmpy_simulate_fmu(tmp_path, byo_fmus) -> None:
    from fmpy import simulate_fmu

    fmu = byo_fmus["boat3"]
    binding = load_binding(boat_binding(tmp_path / "b.toml", fmu, 'method = "cvode"\n'
                                        'rtol = 1e-10'))
    seq = inputs()
    ours = run_hil(FmuPlant(fmu, binding), seq, {"m": 2.75})
    # the same held inputs as fmpy input signals: a repeated time point is a step
    rows = []
    for k, (a, b) in enumerate(seq):
        rows += [(k * STEP, a, b), ((k + 1) * STEP, a, b)]
    signals = np.array(rows, dtype=[("time", float), ("tau_u", float), ("tau_r", float)])
    res = simulate_fmu(str(fmu), validate=False, stop_time=N * STEP, output_interval=STEP,
                       relative_tolerance=1e-10, input=signals, start_values={"m": 2.75},
                       output=list(BOAT_STATES))
    last = {}  # fmpy records input events twice: before and after; keep the value after
    for row in res:
        last[round(float(row["time"]) / STEP)] = [row[n] for n in BOAT_STATES]
    theirs = np.array([last[k + 1] for k in range(N)])
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-6)


def _fmpy_cvode(fmu: Path, seq, step: float, rtol: float) -> np.ndarray:
    from fmpy import simulate_fmu

    rows = [(0.0, *seq[0])]  # a repeated time point only where a level changes
    for k in range(1, len(seq)):
        if seq[k] != seq[k - 1]:
            rows += [(k * step, *seq[k - 1]), (k * step, *seq[k])]
    rows.append((len(seq) * step, *seq[-1]))
    signals = np.array(rows, dtype=[("time", float), ("tau_u", float), ("tau_r", float)])
    res = simulate_fmu(str(fmu), validate=False, stop_time=len(seq) * step,
                       output_interval=step, relative_tolerance=rtol, input=signals,
                       start_values={"m": 2.75}, output=list(BOAT_STATES))
    last = {}
    for row in res:
        last[round(float(row["time"]) / step)] = [row[n] for n in BOAT_STATES]
    return np.array([last[k + 1] for k in range(len(seq))])


def test_cvode_is_as_accurate_as_fmpys_own_at_the_same_tolerance(tmp_path, byo_fmus) -> None:
    """A plant loop sets the inputs every 5 ms step, mostly to the same values: the
    integrator restarts only when one actually changes, so hilbench's CVode error against a
    tight reference stays within 2x of fmpy's own CVode at the same tolerance."""
    fmu, step, n = byo_fmus["boat3"], 0.005, 600
    binding = load_binding(boat_binding(tmp_path / "b.toml", fmu, 'method = "cvode"\n'
                                        'rtol = 1e-6'))
    seq = [inputs(n // 10)[k // 10] for k in range(n)]  # a new level every 0.5 s
    tau_u, tau_r = binding.actuators["tau_u"], binding.actuators["tau_r"]
    plant = FmuPlant(fmu, binding)
    rows = []
    with plant:
        plant.setup({"m": 2.75})
        for k, (a, b) in enumerate(seq):
            plant.set_actuators({tau_u: a, tau_r: b})
            plant.do_step(k * step, step)
            s = plant.read_state()
            rows.append([s[name] for name in BOAT_STATES])
    ours = np.array(rows)
    reference = _fmpy_cvode(fmu, seq, step, 1e-12)
    theirs = _fmpy_cvode(fmu, seq, step, 1e-6)
    err_ours = float(np.max(np.abs(ours - reference)))
    err_theirs = float(np.max(np.abs(theirs - reference)))
    print(f"max error vs rtol 1e-12: hilbench {err_ours:.3g}, fmpy {err_theirs:.3g}")
    assert 0 < err_theirs and err_ours <= 2 * err_theirs, (err_ours, err_theirs)
