"""Small campaigns over the shipped hovercraft scenarios, with 1-2 s runs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[2]
SCEN = ROOT / "scenarios"
HILBENCH = str(Path(os.sys.executable).parent / "hilbench")



@pytest.fixture
def write_campaign(tmp_path):
    """Write a campaign TOML into tmp_path; `{scen}` becomes the scenarios folder."""

    def write(text: str, name: str = "camp.toml") -> Path:
        path = tmp_path / name
        path.write_text(text.replace("{scen}", str(SCEN)))
        return path

    return write


SMALL = """
name = "small"
base = "{scen}/hovercraft_case1.toml"
[set]
duration = 1.0
[matrix]
"plant.parameters.uncertainty" = [0.0, 0.2]
[matrix.loss]
keys = ["link.impair.to_controller.loss", "link.impair.to_plant.loss"]
values = [0.0, 0.2]
[criteria]
max_rmse_pos_m = 5.0
max_deadline_miss_ratio = 1.0
"""
