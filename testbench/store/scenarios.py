"""What a run's scenario was, as it ran, and how two of them differ; and which criteria judge
it (what `compare` gates by default).

Where the scenario comes from: the `scenario.toml` attached to the run's log (the file as it
ran), else the copy a campaign writes into each case's folder, else result.json's
`scenario_path` (the file now, which may have changed since).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from testbench.log.reader import read_attachments
from testbench.log.schemas import ATTACHMENT_SCENARIO
from testbench.results.criteria import effective

MAX_DIFFS = 12


def scenario_text(run_dir: Path, result: dict | None) -> str | None:
    log = run_dir / "log.mcap"
    if log.is_file():
        data = read_attachments(log).get(ATTACHMENT_SCENARIO)
        if data is not None:
            return data.decode(errors="replace")
    given = (result or {}).get("scenario_path")
    for path in [run_dir / ATTACHMENT_SCENARIO, *([Path(given)] if isinstance(given, str)
                                                  and given else [])]:
        if path.is_file():
            try:
                return path.read_text()
            except OSError:
                continue
    return None


def scenario_doc(run_dir: Path, result: dict | None) -> dict[str, Any] | None:
    text = scenario_text(run_dir, result)
    if text is None:
        return None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return None


def flat(doc: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Dotted keys -> values (tables of arrays stay whole)."""
    out: dict[str, Any] = {}
    for k, v in doc.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out.update(flat(v, key))
        else:
            out[key] = v
    return out


def differences(a: dict[str, Any] | None, b: dict[str, Any] | None) -> list[str]:
    """`key: A -> B` for each scenario key that differs (at most MAX_DIFFS, then a count)."""
    if a is None or b is None:
        return [] if a is b else ["the scenario of one side is not readable (no log "
                                  "attachment or scenario file)"]
    fa, fb = flat(a), flat(b)
    lines = [f"{k}: {_show(fa.get(k))} -> {_show(fb.get(k))}"
             for k in sorted(fa.keys() | fb.keys()) if fa.get(k) != fb.get(k)]
    if len(lines) > MAX_DIFFS:
        lines = [*lines[:MAX_DIFFS], f"... {len(lines) - MAX_DIFFS} more keys differ"]
    return lines


def _show(v: Any) -> str:
    if v is None:
        return "(none)"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def judged_by(doc: dict[str, Any] | None) -> dict[str, float]:
    """The criteria a run of this scenario is judged by: its own and the built-in ones."""
    own = (doc or {}).get("criteria")
    crit = {k: float(v) for k, v in own.items()
            if isinstance(v, int | float) and not isinstance(v, bool)} if isinstance(
                own, dict) else {}
    return effective(crit)
