"""A real C FMU that crashes on purpose, built with the project's own FMU build (fmus/build.py
and the FMI layer in fmus/shell/) from a copy of the hovercraft plant folder, and scenarios
that run it under `hilbench run` with a small real controller process."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from fmus.build import FMUS_DIR, build_fmu

HERE = Path(__file__).parent
ROOT = HERE.parents[1]
KINDS = {"none": 0, "segv": 1, "abort": 2, "leak": 3, "exit": 4, "hang": 5}
EXTRA_PARAMS = '''
[parameters.crash_at]
value = 1e9
unit = "s"
description = "simulated time from which the plant misbehaves"
source = "test fixture"

[parameters.crash_kind]
value = 0.0
unit = "1"
description = "0 none, 1 NULL write, 2 abort, 3 leak, 4 exit(3), 5 spin"
source = "test fixture"
'''
CONTROLLER = '''
import resource
import sys
from hil.transports.mavlink.endpoint import ControllerEndpoint
print("RLIMIT_AS", *resource.getrlimit(resource.RLIMIT_AS), file=sys.stderr, flush=True)
args = dict(zip(sys.argv[1::2], sys.argv[2::2]))
ep = ControllerEndpoint(args["--link"], args["--binding"])
ep.serve(lambda t, signals: ({"tau_u": 0.2, "tau_r": 0.05}, {}))
'''
SCENARIO = '''name = "crashy"
duration = {duration}
clock = "{clock}"
seed = 1

[plant]
binding = "{binding}"
step = 0.005
parameters = {{ crash_at = {crash_at}, crash_kind = {kind} }}

[controller]
command = ["{{python}}", "{controller}"]
period = 0.1

[link]
transport = "mavlink"
address = "udp:127.0.0.1:0"

[log]
flush_period_s = {flush}

[criteria]
max_deadline_miss_ratio = 1.0
'''


@pytest.fixture(scope="session")
def crashy_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """fmus/hovercraft with `crash_at` and `crash_kind` parameters, built as FMI 2.0 CS."""
    plants = tmp_path_factory.mktemp("plants")
    folder = plants / "crashy"
    folder.mkdir()
    src = FMUS_DIR / "hovercraft"
    shutil.copy(src / "variables.toml", folder)
    (folder / "params.toml").write_text((src / "params.toml").read_text()
                                        .replace("[initial]", EXTRA_PARAMS + "\n[initial]"))
    model = (src / "model.c").read_text().replace("void model_rhs(", "static void "
                                                  "hovercraft_rhs(")
    (folder / "model.c").write_text(model + (HERE / "crashy_model.c").read_text())
    fmu, _ = build_fmu("crashy", 2, plants_dir=plants, build_dir=plants / "_build")
    return fmu


@pytest.fixture
def crash_scenario(crashy_fmu: Path, tmp_path: Path):
    """A scenario file running the crashy plant: `kind` from KINDS, from `crash_at` s."""

    def make(kind: str = "segv", crash_at: float = 3.42, clock: str = "lockstep",
             duration: float = 30.0, flush: float = 0.02, extra: str = "") -> Path:
        binding = tmp_path / "binding.toml"
        text = (FMUS_DIR / "hovercraft" / "binding.toml").read_text()
        text = text.replace('fmu = "hovercraft"', f'fmu = "{crashy_fmu}"')
        text = text.replace("[signals.parameters]", '[signals.parameters]\n'
                            'crash_at = { var = "crash_at" }\n'
                            'crash_kind = { var = "crash_kind" }')
        binding.write_text(text)
        controller = tmp_path / "controller.py"
        controller.write_text(CONTROLLER)
        path = tmp_path / f"crashy-{kind}.toml"
        path.write_text(SCENARIO.format(duration=duration, clock=clock, binding=binding,
                                        crash_at=crash_at, kind=KINDS[kind],
                                        controller=controller, flush=flush) + extra)
        return path

    return make
