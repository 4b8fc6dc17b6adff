"""Verdicts: pass, fail, error or aborted, each with the reasons a reader needs."""

from __future__ import annotations

from testbench.running.loop import LoopStats
from testbench.scenario.schema import CRITERIA, Scenario


def _lookup(tree: dict, path: str):
    node = tree
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def judge(scenario: Scenario, metrics: dict, stats: LoopStats, error: str) -> tuple[str, list]:
    """`error`: the run could not be carried out; `aborted`: it stopped early; else criteria."""
    if error:
        return "error", [error]
    if stats.aborted:
        return "aborted", [stats.aborted]
    rtf = stats.sim_s / stats.wall_s if stats.wall_s > 0 else 0.0
    tree = {**metrics, "realtime_factor": rtf}
    reasons = []
    for key, limit in scenario.criteria.items():
        path, kind = CRITERIA[key]
        value = _lookup(tree, path)
        if value is None or value != value:  # missing, or NaN
            reasons.append(f"{key}: metric {path} is not available for this run")
        elif kind == "max" and value > limit:
            reasons.append(f"{key}: {path} = {value:.6g} > {limit:g}")
        elif kind == "min" and value < limit:
            reasons.append(f"{key}: {path} = {value:.6g} < {limit:g}")
    return ("fail" if reasons else "pass"), reasons
