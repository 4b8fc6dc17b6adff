"""Finding what `hilbench results add` and `hilbench compare` read: run folders (with
result.json) and campaign folders (with summary.json and runs/<case id>/result.json).

Why its own module: both the store and compare need the same answer to "what is in this
folder", and the same one-line refusal when the answer is nothing or a broken file.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from hil.errors import HilError

RESULT, SUMMARY = "result.json", "summary.json"


class StoreError(HilError):
    """A folder or file the store or compare cannot use: one line, exit code 2."""


@dataclass
class Run:
    """One run: its folder, its result.json (None for a campaign case not run) and, for a
    campaign case, the campaign folder and the summary's entry."""

    dir: Path
    result: dict | None
    campaign_dir: Path | None = None
    case: dict | None = None

    @property
    def id(self) -> str:
        """The case id in a campaign; the scenario name of a lone run."""
        if self.case is not None:
            return str(self.case["id"])
        return str((self.result or {}).get("scenario", self.dir.name))


@dataclass
class Campaign:
    dir: Path
    summary: dict
    runs: list[Run] = field(default_factory=list)


def read_json(path: Path) -> dict:
    try:
        doc = json.loads(path.read_text())
    except OSError as exc:
        raise StoreError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    except ValueError as exc:
        raise StoreError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(doc, dict):
        raise StoreError(f"{path}: expected a JSON object, got {type(doc).__name__}")
    return doc


def load_run(d: Path) -> Run:
    return Run(d.resolve(), read_json(d / RESULT))


def load_campaign(d: Path) -> Campaign:
    summary = read_json(d / SUMMARY)
    cases = summary.get("cases")
    if not isinstance(summary.get("campaign"), str) or not isinstance(cases, list):
        raise StoreError(f"{d / SUMMARY}: not a campaign summary (expected 'campaign' and "
                         "'cases')")
    camp = Campaign(d.resolve(), summary)
    for case in cases:
        if not isinstance(case, dict) or "id" not in case:
            raise StoreError(f"{d / SUMMARY}: a case without an id")
        run_dir = (d / str(case.get("run_dir") or f"runs/{case['id']}")).resolve()
        result = read_json(run_dir / RESULT) if (run_dir / RESULT).is_file() else None
        camp.runs.append(Run(run_dir, result, camp.dir, case))
    return camp


def kind(d: Path) -> str:
    """"campaign", "run" or "" for a folder that is neither."""
    if (d / SUMMARY).is_file():
        return "campaign"
    return "run" if (d / RESULT).is_file() else ""


def find(dirs: list[Path]) -> tuple[list[Campaign], list[Run]]:
    """Every campaign and lone run in or under `dirs` (a run inside a campaign folder is that
    campaign's); each folder at most once."""
    camps: dict[Path, Campaign] = {}
    runs: dict[Path, Run] = {}
    for d in dirs:
        if not d.is_dir():
            raise StoreError(f"{d}: no such folder")
        found = [d] if kind(d) else sorted({p.parent for name in (SUMMARY, RESULT)
                                            for p in d.rglob(name)})
        found = [f for f in found if kind(f)]
        if not found:
            raise StoreError(f"{d}: no run (result.json) or campaign (summary.json) in it")
        for f in found:
            if kind(f) == "campaign" and f.resolve() not in camps:
                camps[f.resolve()] = load_campaign(f)
        for f in found:
            if kind(f) == "run" and f.resolve() not in runs:
                runs[f.resolve()] = load_run(f)
    inside = {r.dir for c in camps.values() for r in c.runs}
    return list(camps.values()), [r for d, r in runs.items() if d not in inside]
