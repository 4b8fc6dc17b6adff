"""junit.xml as CI servers read it: valid against the Jenkins xunit plugin's junit-10.xsd
(tests/campaign/junit-10.xsd, its source named there), with timestamp, hostname, per-case
time, key metrics as properties and the run folder as an attachment; junitparser still reads
it. A real campaign (hilbench campaign) of 1 s lockstep runs: passes, a failure, an error."""

from __future__ import annotations

import socket
import subprocess
import xml.etree.ElementTree as ET
from datetime import datetime
from pathlib import Path

import pytest
import xmlschema
from junitparser import Error, Failure, JUnitXml, Skipped

from testbench.campaign.junit import junit_tree

from .conftest import HILBENCH, SCEN

XSD = Path(__file__).with_name("junit-10.xsd")

CAMPAIGN = """
name = "ci"
base = "{scen}/hovercraft_case1.toml"
[set]
duration = 1.0
[matrix]
"plant.parameters.uncertainty" = [0.0, 0.2]
[criteria]
max_rmse_pos_m = 5.0
max_deadline_miss_ratio = 1.0
[[cases]]
id = "strict"
criteria = { max_rmse_pos_m = 1e-6 }
[[cases]]
id = "crash"
set = { "controller.command" = ["{python}", "-c", "import sys; sys.exit(3)"] }
"""


@pytest.fixture(scope="module")
def schema() -> xmlschema.XMLSchema:
    return xmlschema.XMLSchema(str(XSD))


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("junit")
    (d / "camp.toml").write_text(CAMPAIGN.replace("{scen}", str(SCEN)))
    p = subprocess.run([HILBENCH, "campaign", str(d / "camp.toml"), "--out", str(d / "out"),
                        "--quiet", "-j", "2"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 1, p.stderr  # one failure, one error
    return d / "out"


def test_the_schema_is_the_strict_one(schema) -> None:
    """The old output's flaw is what the schema refuses: `skipped` on <testsuites>."""
    bad = ('<testsuites name="x" tests="0" failures="0" errors="0" skipped="0">'
           '</testsuites>')
    assert not schema.is_valid(bad)
    assert schema.is_valid('<testsuites name="x" tests="0" failures="0" errors="0"/>')
    assert not schema.is_valid('<testsuites><testsuite name="s" tests="1"/></testsuites>')


def test_campaign_junit_validates_against_junit_10(campaign, schema) -> None:
    schema.validate(str(campaign / "junit.xml"))  # raises with the offending path


def test_suites_carry_timestamp_hostname_and_metric_properties(campaign) -> None:
    root = ET.parse(campaign / "junit.xml").getroot()
    suites = root.findall("testsuite")
    assert suites and "skipped" not in root.attrib
    for s in suites:
        assert datetime.fromisoformat(s.get("timestamp", "")).tzinfo is not None
        assert s.get("hostname") == socket.gethostname()
    props = {p.get("name"): p.get("value") for s in suites for p in s.iter("property")}
    assert props["campaign"] == "ci"
    assert float(props["uncertainty=0.2.rmse_pos_m"]) > 0
    assert float(props["strict.wall_s"]) > 0
    assert "crash.rmse_pos_m" not in props  # an errored case has no metrics to show


def test_cases_have_time_and_the_run_folder_attached(campaign) -> None:
    cases = {c.get("name"): c for c in ET.parse(campaign / "junit.xml").iter("testcase")}
    assert set(cases) == {"uncertainty=0", "uncertainty=0.2", "strict", "crash"}
    for name, c in cases.items():
        assert float(c.get("time", "-1")) >= 0
        out = c.findtext("system-out") or ""
        run = (campaign / "runs" / name).resolve()
        assert f"\n[[ATTACHMENT|{run}]]\n" in out  # alone on its line
        assert run.is_dir()
    assert float(cases["uncertainty=0"].get("time", "0")) > 0


def test_junitparser_still_reads_it(campaign) -> None:
    xml = JUnitXml.fromfile(str(campaign / "junit.xml"))
    cases = {c.name: c for s in xml for c in s}
    assert xml.tests == 4 and xml.failures == 1 and xml.errors == 1
    (fail,) = cases["strict"].result
    assert isinstance(fail, Failure) and "rmse" in (fail.message or "")
    (err,) = cases["crash"].result
    assert isinstance(err, Error) and "exited with code 3" in (err.message or "")
    assert cases["uncertainty=0"].is_passed


def test_a_skipped_case_is_valid_too(schema, tmp_path) -> None:
    """A case not run (campaign interrupted) is <skipped>, counted on its suite only."""
    summary = {"campaign": "c", "created": "2026-01-02T03:04:05+0000", "wall_s": 5.0,
               "axes": [], "cases": [
                   {"id": "a", "verdict": "not_run", "reasons": ["not run (interrupted)"],
                    "metrics": {}},
                   {"id": "b", "verdict": "pass", "reasons": [],
                    "metrics": {"wall_s": 1.5, "rmse_pos_m": 0.25}}]}
    tree = junit_tree(summary, base=tmp_path)
    path = tmp_path / "junit.xml"
    tree.write(path, encoding="utf-8", xml_declaration=True)
    schema.validate(str(path))
    suite = tree.getroot().find("testsuite")
    assert suite is not None and suite.get("skipped") == "1" and suite.get("time") == "1.500"
    assert datetime.fromisoformat(suite.get("timestamp", "")).timestamp() == pytest.approx(
        datetime.fromisoformat("2026-01-02T03:04:00+00:00").timestamp())
    skipped = [c for s in JUnitXml.fromfile(str(path)) for c in s
               if c.result and isinstance(c.result[0], Skipped)]
    assert len(skipped) == 1
