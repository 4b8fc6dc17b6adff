"""The metrics table is the one list: the scenario schema takes exactly its criteria, the
verdict judges them by its paths, and the verdict names sit with the verdict (no import cycle
between the campaign's runner and its JUnit writer)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hil.errors import ConfigError
from testbench.campaign.spec import SCENARIO_SCHEMA
from testbench.results.criteria import CRITERIA, METRICS, key_metrics
from testbench.results.verdict import judge, judge_criteria
from testbench.running.loop import LoopStats
from testbench.scenario.schema import load_scenario

ROOT = Path(__file__).parents[2]
ROV = ROOT / "scenarios" / "rov" / "rov_docking_nmpc.toml"


def rov_scenario(tmp_path: Path, criteria: dict[str, float]):
    text = ROV.read_text().replace('"../../fmus', f'"{ROOT}/fmus')
    head, _ = text.split("[criteria]")
    path = tmp_path / "rov.toml"
    path.write_text(head + "[criteria]\n" + "".join(f"{k} = {v!r}\n" for k, v in criteria.items()))
    return load_scenario(path)


def test_the_table_is_consistent() -> None:
    columns = [m.column for m in METRICS]
    assert len(columns) == len(set(columns))
    judged = [m for m in METRICS if m.criterion]
    assert len(CRITERIA) == len(judged)
    for m in judged:
        assert m.compare in ("max", "min") and m.criterion.startswith(m.compare + "_"), m
    assert {"max_mse_x", "max_mse_y", "max_mse_z", "max_mse_psi"} <= set(CRITERIA)
    assert CRITERIA["max_mse_z"] == ("tracking.mse.z", "max")


def test_the_scenario_schema_takes_every_criterion_of_the_table(tmp_path) -> None:
    s = rov_scenario(tmp_path, {k: 1.0 for k in CRITERIA})
    assert set(s.criteria) == set(CRITERIA)
    assert set(SCENARIO_SCHEMA["criteria"]) == set(CRITERIA)  # campaign axis keys too
    with pytest.raises(ConfigError, match="criteria.max_mse_w = 1.0: expected one of the keys"):
        rov_scenario(tmp_path, {"max_mse_w": 1.0})


def test_a_violated_max_mse_z_fails_the_run_naming_it(tmp_path) -> None:
    s = rov_scenario(tmp_path, {"max_mse_z": 1e-3, "max_mse_x": 1e-3})
    stats = LoopStats(sim_s=1.0, wall_s=0.5)
    metrics = {"tracking": {"mse": {"x": 1e-4, "y": 1e-4, "z": 0.5, "psi": 1e-4}}}
    assert judge(s, metrics, stats, "") == ("fail", ["max_mse_z: tracking.mse.z = 0.5 > 0.001"])
    metrics["tracking"]["mse"]["z"] = 1e-4
    assert judge(s, metrics, stats, "") == ("pass", [])
    del metrics["tracking"]["mse"]["z"]  # a plant without depth: the criterion cannot hold
    assert judge(s, metrics, stats, "")[1] == [
        "max_mse_z: metric tracking.mse.z is not available for this run"]


def test_min_criteria_and_top_level_numbers() -> None:
    result = {"metrics": {}, "realtime_factor": 0.8, "wall_s": 2.0}
    assert judge_criteria({"min_realtime_factor": 0.9}, result) == (
        "fail", ["min_realtime_factor: realtime_factor = 0.8 < 0.9"])
    assert key_metrics(result)["realtime_factor"] == 0.8 and key_metrics(result)["wall_s"] == 2.0


def test_every_summary_row_has_every_column() -> None:
    row = key_metrics({"metrics": {"tracking": {"mse": {"z": 0.25}}}})
    assert list(row) == [m.column for m in METRICS] and row["mse_z"] == 0.25


CAMPAIGN = ["execute", "junit", "plots", "report", "spec"]


@pytest.mark.parametrize("module", CAMPAIGN)
def test_each_campaign_module_imports_alone(module: str) -> None:
    """An import-time cycle would fail here for one of the modules (partly initialised)."""
    code = f"import testbench.campaign.{module}"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr


def test_junit_does_not_need_the_runner() -> None:
    code = ("import sys, testbench.campaign.junit\n"
            "assert 'testbench.campaign.execute' not in sys.modules\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
