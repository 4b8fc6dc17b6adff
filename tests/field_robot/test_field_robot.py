"""The field robot: the FMU validates and its kinematics match hand numbers (traction on
and off the patch, the yaw-rate limit, 5 Hz seeded noise); a closed-loop `hilbench run`
with the real controller learns alpha on the low-traction patch."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from fmpy.validation import validate_fmu

from fmus.build import ensure_fmu
from testbench.cli import main as cli_main
from testbench.log.reader import read_log
from tests.fmus.helpers import Plant, extract_fmu

ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def plant_dir(tmp_path_factory: pytest.TempPathFactory) -> str:
    return extract_fmu(ensure_fmu("field_robot", 2), tmp_path_factory.mktemp("fr"))


@pytest.mark.parametrize("version", [2, 3])
def test_validates(version: int) -> None:
    assert validate_fmu(str(ensure_fmu("field_robot", version))) == []


def test_kinematics_on_and_off_the_patch(plant_dir: str) -> None:
    """At psi = 30 deg, v = 1: off the patch x' = 0.95 cos 30 = 0.8227, y' = 0.475; on it
    (x = 22 m) alpha = 0.7; psi' = kappa r with r clipped at 0.1: 0.09 and 0.06."""
    off = Plant(plant_dir, 2, "off")
    on = Plant(plant_dir, 2, "on")
    try:
        off.initialize(noise_on=0.0, psi0=math.radians(30.0), r_cmd=0.3)
        on.initialize(noise_on=0.0, psi0=math.radians(30.0), x0=22.0, r_cmd=-0.05)
        assert off.get(["der_x", "der_y", "der_psi"]) == pytest.approx(
            [0.95 * math.cos(math.radians(30)), 0.475, 0.09], abs=1e-6)
        assert on.get(["der_x", "alpha", "kappa", "der_psi"]) == pytest.approx(
            [0.7 * math.cos(math.radians(30)), 0.7, 0.6, -0.03], abs=1e-6)
    finally:
        off.close()
        on.close()


def test_noise_is_seeded_at_5_hz(plant_dir: str) -> None:
    def run(seed: float) -> list[float]:
        p = Plant(plant_dir, 2, f"n{seed}")
        try:
            p.initialize(noise_seed=seed)
            out = []
            for _ in range(10):
                p.step(0.1)
                out.append(p.get(["v_m"])[0])
            return out
        finally:
            p.close()
    a, b = run(2.0), run(2.0)
    assert a == b and a[1] == a[2] and a[0] != a[1]  # a new draw every 0.2 s (t = 0.2 k)


def test_closed_loop_learns_the_patch(tmp_path: Path, capsys) -> None:
    text = (ROOT / "scenarios" / "field_robot" / "field_path_nmhe.toml").read_text()
    text = text.replace('"../../fmus', f'"{ROOT}/fmus').replace("duration = 100.0",
                                                                 "duration = 30.0")
    path = tmp_path / "fr.toml"
    path.write_text(text)
    code = cli_main(["run", str(path), "--out", str(tmp_path / "run")])
    capsys.readouterr()
    result = json.loads((tmp_path / "run" / "result.json").read_text())
    assert code == 0 and result["verdict"] == "pass", result["reasons"]
    assert result["metrics"]["tracking"]["mean_euclidean_m"] < 0.1
    alpha = [m.data["value"] for m in read_log(tmp_path / "run" / "log.mcap",
                                                ["/controller/telemetry"])
             if m.data["name"] == "alpha_hat" and 25.0 <= m.data["sample_t"] <= 30.0]
    assert sum(alpha) / len(alpha) == pytest.approx(0.7, abs=0.05)
