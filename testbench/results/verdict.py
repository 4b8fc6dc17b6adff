"""Verdicts: pass, fail, error or aborted, each with the reasons a reader needs.

The verdict names live here, beside the judging, so the campaign's runner and its JUnit
writer both read them from the verdict rather than from each other.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, SupportsFloat

from testbench.results.criteria import CRITERIA, value

if TYPE_CHECKING:
    from testbench.running.loop import LoopStats
    from testbench.scenario.schema import Scenario

VERDICTS = ("pass", "fail", "error", "aborted")
NOT_RUN = "not_run"  # a campaign case that never ran (interrupted): not a verdict of a run


def judge(scenario: Scenario, metrics: dict, stats: LoopStats, error: str) -> tuple[str, list]:
    """`error`: the run could not be carried out; `aborted`: it stopped early; else criteria."""
    if error:
        return "error", [error]
    if stats.aborted:
        return "aborted", [stats.aborted]
    rtf = stats.sim_s / stats.wall_s if stats.wall_s > 0 else 0.0
    return judge_criteria(scenario.criteria, {"metrics": metrics, "realtime_factor": rtf})


def judge_criteria(criteria: dict[str, float], result: dict) -> tuple[str, list[str]]:
    """`pass`, or `fail` with one reason per criterion that does not hold (or has no metric)
    in a result.json-shaped dict; split from `judge` so it can be checked without a run."""
    reasons = []
    for key, limit in criteria.items():
        path, kind = CRITERIA[key]
        v = value(result, path)
        if not isinstance(v, SupportsFloat) or v != v:  # missing (None), or NaN
            reasons.append(f"{key}: metric {path} is not available for this run")
        elif kind == "max" and float(v) > limit:
            reasons.append(f"{key}: {path} = {v:.6g} > {limit:g}")
        elif kind == "min" and float(v) < limit:
            reasons.append(f"{key}: {path} = {v:.6g} < {limit:g}")
    return ("fail" if reasons else "pass"), reasons
