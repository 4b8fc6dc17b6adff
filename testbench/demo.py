"""The demo (`make demo`): a small built-in campaign on the hovercraft (`campaigns/demo.toml`):
the paper's Case 1 and Case 2 in lockstep, and Case 1 under loss, jitter and an outage with
the failsafe. Prints the summary table, the tracking error next to the paper's Table 1-2
DMPC values, and the path of the report."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from testbench.campaign.execute import run_campaign
from testbench.commands.campaign import summary_text

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGN = ROOT / "campaigns" / "demo.toml"
PAPER_CASES = ("case1", "case2")  # case ids of the demo campaign
# Paper 000, Tables 1-2, DMPC column (MSE with disturbances)
PAPER_DMPC = {"case1": {"x": 0.3986, "y": 0.0339, "psi": 0.0049},
              "case2": {"x": 0.0034, "y": 0.0342, "psi": 0.2438}}


def comparison_table(results: dict[str, dict]) -> str:
    lines = ["  MSE (hilbench DMPC vs paper's DMPC)",
             f"  {'case':<6} {'axis':<4} {'hilbench':>10} {'paper':>10}"]
    for case, result in results.items():
        mse = result.get("metrics", {}).get("tracking", {}).get("mse", {})
        for axis, paper in PAPER_DMPC[case].items():
            ours = mse.get(axis)
            shown = f"{ours:10.4f}" if ours is not None else f"{'-':>10}"
            lines.append(f"  {case:<6} {axis:<4} {shown} {paper:10.4f}")
    return "\n".join(lines)


def main(out: Path = ROOT / "runs" / "demo", jobs: int | None = None) -> int:
    summary, out = run_campaign(CAMPAIGN, out, jobs=jobs)
    print(f"== campaign {summary['campaign']}: {summary['description']}")
    print(summary_text(summary))
    results = {}
    for case in PAPER_CASES:
        path = out / "runs" / case / "result.json"
        if path.exists():
            results[case] = json.loads(path.read_text())
    print(comparison_table(results))
    print(f"  report: {out / 'report.html'}")
    return 0 if summary["passed"] and not summary["interrupted"] else 1


if __name__ == "__main__":
    sys.exit(main())
