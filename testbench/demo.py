"""The demo (`make demo`): the hovercraft paper's two cases on the built-in plant, in lockstep,
with the tracking error next to the paper's Table 1-2 DMPC values."""

from __future__ import annotations

import sys
from pathlib import Path

from testbench.commands.run import summary_table
from testbench.config import load_scenario
from testbench.run import run_scenario

ROOT = Path(__file__).resolve().parents[1]
CASES = {"case1": "hovercraft_case1.toml", "case2": "hovercraft_case2.toml"}
# Paper 000, Tables 1-2, DMPC column (MSE with disturbances)
PAPER_DMPC = {"case1": {"x": 0.3986, "y": 0.0339, "psi": 0.0049},
              "case2": {"x": 0.0034, "y": 0.0342, "psi": 0.2438}}


def comparison_table(results: dict[str, dict]) -> str:
    lines = ["  MSE (hilbench DMPC vs paper's DMPC)",
             f"  {'case':<6} {'axis':<4} {'hilbench':>10} {'paper':>10}"]
    for case, result in results.items():
        mse = result["metrics"].get("tracking", {}).get("mse", {})
        for axis, paper in PAPER_DMPC[case].items():
            ours = mse.get(axis)
            shown = f"{ours:10.4f}" if ours is not None else f"{'-':>10}"
            lines.append(f"  {case:<6} {axis:<4} {shown} {paper:10.4f}")
    return "\n".join(lines)


def main(out: Path = ROOT / "runs" / "demo") -> int:
    results = {}
    for case, file in CASES.items():
        scenario = load_scenario(ROOT / "scenarios" / file)
        print(f"== {scenario.name}: {scenario.description}", flush=True)
        outcome = run_scenario(scenario, out / case)
        print(summary_table(outcome.result))
        results[case] = outcome.result
    print(comparison_table(results))
    print(f"  logs and results: {out}")
    return 0 if all(r["verdict"] == "pass" for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
