"""Campaign machinery: overhead per case, parallel throughput, and the report's build time.

Why: a campaign's value is many runs; what the machinery adds to each run (spawning the pool
worker, writing the case folder, collecting the result, the report) must stay small next to
a short run, and lockstep cases must keep every core busy. Measured in one process, on the
same machine state:

- `single_run_s`: one short lockstep run of Case 1 (`run_scenario` in this process, its
  controller process included), the mean of a few;
- `campaign_j1`: the same cases as a campaign with `-j 1`; overhead per case = its wall per
  case - `single_run_s` (spawn, case folder, collect; the report is timed on its own);
- `campaign_j2`: `n_cases` cases with `-j 2`; throughput against 2 x the single run's rate
  (target >= 80 %);
- `report_s`: building summary, junit and report.html (with every case page) of the
  `n_cases` campaign (target < 30 s).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from testbench.campaign.execute import Progress, execute, write_outputs
from testbench.campaign.spec import load_campaign
from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario

REPO = Path(__file__).resolve().parent.parent
THROUGHPUT_MIN = 0.8
REPORT_MAX_S = 30.0
N_SINGLE = 4


def target(value: float, goal: float, met: bool) -> dict:
    return {"value": value, "target": goal, "met": bool(met)}


def _campaign(folder: Path, n_cases: int, duration: float) -> Path:
    seeds = ", ".join(str(s) for s in range(1, n_cases + 1))
    path = folder / f"bench_{n_cases}.toml"
    path.write_text(f"""
name = "bench"
base = "{REPO / 'scenarios' / 'hovercraft_case1.toml'}"
[set]
duration = {duration}
"link.impair.to_controller.loss" = 0.02
"criteria.max_deadline_miss_ratio" = 1.0
[matrix]
seed = [{seeds}]
""")
    return path


def run(n_cases: int = 100, duration: float = 2.0) -> dict:
    cpus = os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="hilbench-bench-campaign-") as tmp:
        tmp_path = Path(tmp)
        small = load_campaign(_campaign(tmp_path, N_SINGLE, duration))
        singles = []
        for case in small.cases:
            d = tmp_path / "single" / case.id
            d.mkdir(parents=True)
            (d / "scenario.toml").write_text(case.text)
            t0 = time.monotonic()
            run_scenario(load_scenario(d / "scenario.toml"), d, say=lambda *_: None)
            singles.append(time.monotonic() - t0)
        single = sum(singles[1:]) / len(singles[1:])  # the first one warms the caches
        j1 = execute(small, tmp_path / "j1", jobs=1, progress=Progress(N_SINGLE, enabled=False))
        per_case_j1 = j1.wall_s / N_SINGLE
        big = load_campaign(_campaign(tmp_path, n_cases, duration))
        j2 = execute(big, tmp_path / "j2", jobs=2, progress=Progress(n_cases, enabled=False))
        t0 = time.monotonic()
        summary = write_outputs(big, tmp_path / "j2", j2)
        report_s = time.monotonic() - t0
        rate = n_cases / j2.wall_s
        ideal = min(2, cpus) / single
        passed = summary["counts"]["pass"]
    return {
        "n_cases": n_cases, "duration_s": duration, "cpu_count": cpus,
        "single_run_s": single, "single_runs_s": singles,
        "campaign_j1_wall_per_case_s": per_case_j1,
        "overhead_per_case_s": per_case_j1 - single,
        "report_per_case_s": report_s / n_cases,
        "campaign_j2_wall_s": j2.wall_s, "throughput_cases_per_s": rate,
        "ideal_cases_per_s": ideal, "throughput_ratio": rate / ideal,
        "report_s": report_s, "cases_passed": passed,
        "targets": {
            "throughput_ratio": target(rate / ideal, THROUGHPUT_MIN,
                                       rate / ideal >= THROUGHPUT_MIN),
            "report_s": target(report_s, REPORT_MAX_S, report_s < REPORT_MAX_S),
            "all_cases_completed": target(len(j2.results), n_cases,
                                          len(j2.results) == n_cases),
        },
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
