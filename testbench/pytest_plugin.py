"""pytest plugin: HIL runs and campaigns inside a user's tests.

    def test_case1_tracks(hil_run):
        result = hil_run("scenarios/hovercraft_case1.toml", clock="lockstep", duration=10.0)
        assert result.verdict == "pass"
        assert result.metrics.tracking.rmse_pos_m < 1.25

    def test_loss_campaign(hil_campaign):
        summary = hil_campaign("campaigns/loss_delay.toml", jobs=2)
        assert summary.counts.error == 0

Why fixtures (not a library call): pytest gives each test its own folder for the logs
(`tmp_path`), and the runs' folders are named in the failure output. Nested dicts of the
result are attribute-accessible, so assertions read like the result.json they come from.
Registered through the `pytest11` entry point `hilbench`; `-p testbench.pytest_plugin` loads
it where the package is not installed.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from hil.errors import ConfigError, Problem


class AttrDict(dict):
    """A dict whose keys are also attributes, recursively (`r.metrics.tracking.rmse_pos_m`)."""

    def __getattr__(self, name: str) -> Any:
        try:
            return self[name]
        except KeyError:
            raise AttributeError(f"no key {name!r}; keys: {sorted(self)}") from None

    def __setattr__(self, name: str, value: Any) -> None:
        self[name] = value


def wrap(value: Any) -> Any:
    if isinstance(value, dict):
        return AttrDict({k: wrap(v) for k, v in value.items()})
    if isinstance(value, list):
        return [wrap(v) for v in value]
    return value


def _find(path: str | Path, root: Path) -> Path:
    """Relative to the working directory, else to the pytest root directory."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    return root / p if (root / p).exists() else p


def _quiet(*_: Any) -> None:
    pass


def run_one(scenario: str | Path, out: Path, *, clock: str | None = None,
            seed: int | None = None, duration: float | None = None,
            overrides: dict[str, Any] | None = None) -> AttrDict:
    """One scenario, with dotted-key overrides, into `out`; the result as an AttrDict."""
    import tomli_w

    from testbench.campaign.spec import absolute_paths, check_key, set_key
    from testbench.running.supervisor import run_supervised
    from testbench.scenario.schema import load_scenario

    scenario = Path(scenario)
    try:
        doc = tomllib.loads(scenario.read_text())
    except FileNotFoundError:
        raise ConfigError([Problem(str(scenario), "(file)", None, "an existing scenario file")]) \
            from None
    absolute_paths(doc, scenario.parent)
    values = dict(overrides or {})
    values.update({k: v for k, v in (("clock", clock), ("seed", seed),
                                      ("duration", duration)) if v is not None})
    problems = [Problem(str(scenario), k, v, expected) for k, v in values.items()
                if (expected := check_key(doc, k))]
    if problems:
        raise ConfigError(problems)
    for k, v in values.items():
        set_key(doc, k, v)
    out.mkdir(parents=True, exist_ok=True)
    (out / "scenario.toml").write_text(tomli_w.dumps(doc))
    # supervised: an FMU that crashes fails this test (verdict error), not the session
    result = wrap(run_supervised(load_scenario(out / "scenario.toml"), out, say=_quiet).result)
    result["out_dir"] = out
    result["passed"] = result["verdict"] == "pass"
    return result


@pytest.fixture
def hil_run(request: pytest.FixtureRequest, tmp_path: Path) -> Callable[..., AttrDict]:
    """`hil_run(scenario, clock=, seed=, duration=, overrides={dotted.key: value}, out=)`
    runs one scenario (its own controller process and log) and returns result.json."""
    root = request.config.rootpath
    count = [0]

    def run(scenario: str | Path, *, clock: str | None = None, seed: int | None = None,
            duration: float | None = None, overrides: dict[str, Any] | None = None,
            out: str | Path | None = None) -> AttrDict:
        count[0] += 1
        where = Path(out) if out is not None else tmp_path / f"hil_run_{count[0]}"
        return run_one(_find(scenario, root), where, clock=clock, seed=seed,
                       duration=duration, overrides=overrides)

    return run


@pytest.fixture
def hil_campaign(request: pytest.FixtureRequest, tmp_path: Path) -> Callable[..., AttrDict]:
    """`hil_campaign(file, jobs=, out=, resume=, report=)` runs a campaign and returns its
    summary.json (`.cases`, `.counts`, `.passed`, `.out_dir`, `.case(id)`)."""
    from testbench.campaign.execute import run_campaign

    root = request.config.rootpath
    count = [0]

    def run(file: str | Path, *, jobs: int | None = None, out: str | Path | None = None,
            resume: bool = False, report: bool = True) -> AttrDict:
        count[0] += 1
        where = Path(out) if out is not None else tmp_path / f"hil_campaign_{count[0]}"
        summary, out_dir = run_campaign(_find(file, root), where, jobs=jobs, resume=resume,
                                        progress=False, report=report)
        doc = wrap(summary)
        doc["out_dir"] = out_dir
        by_id = {c["id"]: c for c in doc["cases"]}
        dict.__setitem__(doc, "case", by_id.__getitem__)
        return doc

    return run
