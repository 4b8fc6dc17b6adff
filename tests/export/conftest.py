"""Real runs for the export, store and compare tests: the shipped scenarios, shortened (a
copy in a temporary folder with a short `duration` and the binding's path made absolute),
run with the real `hilbench run` in lockstep."""

from __future__ import annotations

import os
import subprocess
import tomllib
from pathlib import Path

import pytest
import tomli_w

ROOT = Path(__file__).parents[2]
SCEN = ROOT / "scenarios"
HILBENCH = str(Path(os.sys.executable).parent / "hilbench")


def short_scenario(src: Path, dst: Path, duration: float, **changes: object) -> Path:
    """A copy of a shipped scenario that runs `duration` s; `changes` are dotted keys."""
    doc = tomllib.loads(src.read_text())
    doc["duration"] = duration
    doc["plant"]["binding"] = str((src.parent / doc["plant"]["binding"]).resolve())
    for key, value in changes.items():
        *parents, last = key.split(".")
        node = doc
        for p in parents:
            node = node.setdefault(p, {})
        node[last] = value
    dst.write_text(tomli_w.dumps(doc))
    return dst


def hilbench(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([HILBENCH, *args], capture_output=True, text=True, timeout=timeout)


def run(scenario: Path, out: Path) -> Path:
    p = hilbench("run", str(scenario), "--out", str(out))
    assert p.returncode in (0, 1), p.stderr
    assert (out / "result.json").exists(), p.stdout + p.stderr
    return out


@pytest.fixture(scope="session")
def mavlink_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("mav")
    return run(short_scenario(SCEN / "hovercraft_case1.toml", d / "h.toml", 2.0), d / "run")


@pytest.fixture(scope="session")
def can_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("can")
    return run(short_scenario(SCEN / "rov" / "rov_docking_bsc.toml", d / "r.toml", 1.0),
               d / "run")


CAMPAIGN = """
name = "gate"
base = "{scen}/hovercraft_case1.toml"
[set]
duration = 1.0
{extra}
[matrix]
"plant.parameters.uncertainty" = [0.0, 0.2]
[criteria]
max_rmse_pos_m = 5.0
max_deadline_miss_ratio = 1.0
[[cases]]
id = "edge"
{edge}
"""


def campaign(d: Path, extra: str = "", edge: str = "") -> Path:
    """A real 3-case campaign of 1 s lockstep runs, run with `hilbench campaign`."""
    d.mkdir(parents=True, exist_ok=True)
    (d / "c.toml").write_text(CAMPAIGN.replace("{scen}", str(SCEN)).replace(
        "{extra}", extra).replace("{edge}", edge))
    p = hilbench("campaign", str(d / "c.toml"), "--out", str(d / "out"), "--quiet", "-j", "2")
    assert p.returncode in (0, 1), p.stderr
    return d / "out"


@pytest.fixture(scope="session")
def campaigns(tmp_path_factory) -> tuple[Path, Path]:
    """A baseline and a candidate whose link loses frames and whose `edge` case fails."""
    d = tmp_path_factory.mktemp("camps")
    a = campaign(d / "a")
    b = campaign(d / "b", extra='"link.impair.to_controller.loss" = 0.3',
                 edge="criteria = { max_rmse_pos_m = 1e-6 }")
    return a, b
