"""Cross-check: the FMI 2.0 FMU in libcosimpy (subprocess) equals the same FMU in fmpy."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.fmus.helpers import INPUTS, STATES, piecewise_inputs, run_inputs

pytest.importorskip("libcosimpy")

DRIVER = Path(__file__).with_name("libcosim_driver.py")
DISTURBED = dict(wind_on=1.0, wave_on=1.0, uncertainty=0.1)
STEP = 0.05


def run_libcosim(tmp_path: Path, fmu: Path, vr: dict[str, int], inputs: list) -> np.ndarray:
    cfg = {
        "fmu": str(fmu),
        "step_size": STEP,
        "out": str(tmp_path / "rows.json"),
        "initial": [[vr[n], v] for n, v in DISTURBED.items()],
        "input_vrs": [vr[n] for n in INPUTS],
        "output_vrs": [vr[n] for n in STATES],
        "inputs": [list(row) for row in inputs],
    }
    (tmp_path / "cfg.json").write_text(json.dumps(cfg))
    result = subprocess.run(
        [sys.executable, str(DRIVER), str(tmp_path / "cfg.json")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, f"libcosim driver failed:\n{result.stdout}\n{result.stderr}"
    return np.array(json.loads((tmp_path / "rows.json").read_text()))


def test_libcosim_matches_fmpy(tmp_path: Path, fmu_paths: dict, make_plant) -> None:
    inputs = piecewise_inputs(200, hold=15, seed=3)
    plant = make_plant(2)
    plant.initialize(**DISTURBED)
    expected = np.array(run_inputs(plant, inputs, STEP))
    actual = run_libcosim(tmp_path, fmu_paths[2], plant.vr, inputs)
    assert actual.shape == expected.shape
    np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-9)
