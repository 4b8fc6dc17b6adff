"""The shipped helicopter scenarios and campaigns load (every problem would be reported)."""

from __future__ import annotations

from pathlib import Path

import pytest

from testbench.campaign.spec import load_campaign
from testbench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios" / "helicopter").glob("*.toml")),
                         ids=lambda p: p.stem)
def test_scenario_loads(path: Path) -> None:
    s = load_scenario(path)
    assert s.criteria["max_rmse_pos_m"] <= 0.2


@pytest.mark.parametrize("name, cases", [("helicopter_paper", 5), ("helicopter_rates", 27),
                                         ("helicopter_rates_lockstep", 27)])
def test_campaign_loads(name: str, cases: int) -> None:
    assert len(load_campaign(ROOT / "campaigns" / f"{name}.toml").cases) == cases
