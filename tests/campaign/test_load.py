"""The machine's load around realtime cases: recorded in summary.json, flagged in the report."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from testbench.campaign.load import case_load, load_1m, overloaded

from .conftest import HILBENCH


def test_load_readings(tmp_path: Path) -> None:
    f = tmp_path / "loadavg"
    f.write_text("3.50 2.00 1.00 3/136 29218\n")
    assert load_1m(f) == 3.5 and load_1m(tmp_path / "none") is None
    assert case_load(None, 1.5)["load_1m"] == 1.5 and case_load(None, None)["load_1m"] is None
    row = {"clock": "realtime", "load_1m": 2.5, "cpus": 2}
    assert overloaded(row) and not overloaded({**row, "load_1m": 2.0})
    assert not overloaded({**row, "clock": "lockstep"}) and not overloaded({"clock": "realtime"})


def _case(cid: str, clock: str, **load) -> dict:
    return {"id": cid, "axes": {}, "axis_values": {}, "explicit": True, "repeat": 0,
            "base": "b.toml", "verdict": "pass", "reasons": [], "seed": 1, "clock": clock,
            "duration": 1.0, "hash": "h", "run_dir": f"runs/{cid}", "resumed": False,
            "metrics": {}, **load}


def test_the_report_flags_an_overloaded_realtime_case(tmp_path: Path) -> None:
    cases = [_case("calm", "realtime", load_1m=0.5, cpus=4, overloaded=False),
             _case("busy", "realtime", load_1m=9.25, cpus=2, overloaded=True),
             _case("fast", "lockstep")]
    summary = {"campaign": "load", "description": "", "file": "c.toml", "hilbench": "x",
               "axes": [], "repeats": 1, "backend": "local", "workers": 1, "wall_s": 1.0,
               "interrupted": False, "counts": {"pass": 3}, "passed": True, "cases": cases}
    for c in cases:
        (tmp_path / c["run_dir"]).mkdir(parents=True)
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    p = subprocess.run([HILBENCH, "report", str(tmp_path), "-j", "1"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    html = (tmp_path / "report.html").read_text()
    line = html.split('<p id="overloaded">', 1)[1].split("</p>", 1)[0]
    assert "1 realtime case(s)" in line and "busy (load 9.25 on 2 CPUs)" in line
    assert "calm" not in line
    rows = {r.split("</a>", 1)[0].rsplit(">", 1)[-1]: r for r in html.split("<tr>")[1:]
            if "</a>" in r}
    assert 'class="overloaded"' in rows["busy"]
    assert 'class="overloaded"' not in rows["calm"] + rows["fast"]
    assert 'class="overloaded"' in (tmp_path / "runs" / "busy" / "report.html").read_text()


def test_the_terminal_summary_flags_an_overloaded_realtime_case() -> None:
    from testbench.commands.campaign import summary_text

    cases = [_case("calm", "realtime", load_1m=0.5, cpus=4),
             _case("busy", "realtime", load_1m=9.25, cpus=2), _case("fast", "lockstep")]
    text = summary_text({"axes": [], "cases": cases, "counts": {"pass": 3}, "wall_s": 1.0})
    rows = {line.split()[0]: line for line in text.splitlines()[1:4]}
    assert "(overloaded)" in rows["busy"] and "(overloaded)" not in rows["calm"] + rows["fast"]
    assert "1 realtime case(s) ran on an overloaded machine" in text
