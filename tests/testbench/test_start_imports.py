"""What `hilbench run` loads before it forks its plant worker: every module here is on the
way to the controller's start (the worker starts it), so the heavy ones the parent does not
need wait for the worker, where they overlap the controller's own start-up."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PRE_FORK = """
import sys
from testbench.cli import build_parser
build_parser().parse_args(["run", "scenarios/hovercraft_case1.toml"])
from testbench.running.out_dir import refuse_reuse
from testbench.running.supervisor import run_supervised
from testbench.scenario.schema import load_scenario
load_scenario("scenarios/hovercraft_case1.toml", {"clock": None, "seed": None})
print(" ".join(m for m in ("numpy", "importlib.metadata", "fmpy", "mcap", "ctypes.util")
               if m in sys.modules))
"""


def test_the_parent_loads_no_numpy_fmpy_mcap_nor_metadata_before_the_fork():
    done = subprocess.run([sys.executable, "-c", PRE_FORK], capture_output=True, text=True,
                          cwd=ROOT, check=True)
    assert done.stdout.split() == []

