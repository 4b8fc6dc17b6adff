"""summary.json's content: every case with its axis values, verdict, reasons, key metrics and,
for a realtime case, the machine's load while it ran.

Why its own module: it is pure (a campaign and its results in, a dict out), so `hilbench
report` and the tests can reason about rows without the pool machinery of `execute`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from testbench.campaign.load import overloaded
from testbench.campaign.spec import Campaign, Case, hilbench_version
from testbench.results.criteria import key_metrics
from testbench.results.verdict import NOT_RUN, VERDICTS


@dataclass
class Execution:
    """What running a campaign did: results by case id, which were resumed, how it ran."""

    results: dict[str, dict] = field(default_factory=dict)
    resumed: set[str] = field(default_factory=set)
    interrupted: bool = False
    wall_s: float = 0.0
    backend: str = "local"
    workers: int = 1


def summary(campaign: Campaign, out_dir: Path, ex: Execution) -> dict:
    """summary.json: every case with its axis values, verdict, reasons and key metrics."""
    cases, counts = [], {v: 0 for v in (*VERDICTS, NOT_RUN)}
    for c in campaign.cases:
        r = ex.results.get(c.id)
        verdict = r.get("verdict", "error") if r else NOT_RUN
        counts[verdict] = counts.get(verdict, 0) + 1
        cases.append(_case_entry(c, r, verdict, c.id in ex.resumed))
    return {
        "campaign": campaign.name, "description": campaign.description,
        "file": str(campaign.path), "hilbench": hilbench_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "axes": [{"name": a.name, "keys": list(a.keys), "labels": list(a.labels),
                  "values": list(a.values)} for a in campaign.axes],
        "repeats": campaign.repeats, "backend": ex.backend, "workers": ex.workers,
        "wall_s": ex.wall_s, "interrupted": ex.interrupted, "counts": counts,
        "passed": counts["pass"] == len(campaign.cases),
        "cases": cases,
    }


def _case_entry(c: Case, r: dict | None, verdict: str, resumed: bool) -> dict:
    return {"id": c.id, "axes": dict(c.axes), "axis_values": dict(c.axis_values),
            "explicit": c.explicit, "repeat": c.repeat, "base": str(c.base),
            "verdict": verdict,
            "reasons": list(r.get("reasons", [])) if r else ["not run (campaign interrupted)"],
            "seed": c.seed, "clock": c.clock, "duration": c.duration, "hash": c.hash,
            "run_dir": f"runs/{c.id}", "resumed": resumed,
            "metrics": key_metrics(r) if r else {}, **_load_fields(c, r)}


def _load_fields(c: Case, r: dict | None) -> dict:
    """A realtime case's machine load (`load_1m`, `cpus`, ...) and whether it was overloaded."""
    load = (r or {}).get("load")
    if c.clock != "realtime" or not isinstance(load, dict):
        return {}
    row = {k: load.get(k) for k in ("load_1m", "load_1m_start", "load_1m_end", "cpus")}
    return {**row, "overloaded": overloaded({**row, "clock": c.clock})}
