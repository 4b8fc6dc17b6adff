"""`mse_z` end to end: a one-case ROV campaign whose `max_mse_z` is violated fails with a
reason naming it, and every surface built from the metrics table shows it: the run summary,
summary.json, junit.xml and report.html, with every table path found in the real result.json."""

from __future__ import annotations

import json

from junitparser import Failure, JUnitXml

from testbench.campaign.execute import run_campaign
from testbench.campaign.report import COLUMNS
from testbench.commands.run import summary_table
from testbench.results.criteria import CRITERIA, METRICS, REPORTED, value

from .conftest import SCEN

ROV = """
name = "rov-z"
base = "{scen}/rov/rov_docking_nmpc.toml"
[set]
duration = 1.0
[criteria]
max_mse_z = 0.0
[[cases]]
id = "docking"
"""


def test_a_violated_max_mse_z_shows_on_every_surface(tmp_path) -> None:
    path = tmp_path / "rov.toml"
    path.write_text(ROV.replace("{scen}", str(SCEN)))
    summary, out = run_campaign(path, tmp_path / "out", jobs=1, progress=False)
    (case,) = summary["cases"]
    assert case["verdict"] == "fail"
    assert case["reasons"][0].startswith("max_mse_z: tracking.mse.z = ")

    result = json.loads((out / case["run_dir"] / "result.json").read_text())
    missing = [m.path for m in METRICS if not isinstance(value(result, m.path), int | float)]
    assert missing == []  # the table's paths are where metrics.py puts the numbers
    assert "MSE x, y, z, psi" in summary_table(result)

    on_disk = json.loads((out / "summary.json").read_text())["cases"][0]["metrics"]
    assert on_disk["mse_z"] == result["metrics"]["tracking"]["mse"]["z"] > 0
    criteria_columns = {m.column for m in METRICS if m.criterion}
    assert len(criteria_columns) == len(CRITERIA)
    assert criteria_columns <= set(on_disk) and criteria_columns <= {c for c, _ in COLUMNS}

    html = (out / "report.html").read_text()
    assert all(f"<th>{m.label}</th>" in html for m in REPORTED)
    assert "<td class=l>MSE z</td>" in (out / case["run_dir"] / "report.html").read_text()

    (tc,) = [c for s in JUnitXml.fromfile(str(out / "junit.xml")) for c in s]
    (failure,) = tc.result
    assert isinstance(failure, Failure) and failure.message.startswith("max_mse_z:")
    assert "mse_z=" in tc.system_out
