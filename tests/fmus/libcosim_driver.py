"""Run one FMU in libcosimpy, stepping one step at a time with overridden inputs.

Usage: python libcosim_driver.py CONFIG.json. The config holds ``fmu``, ``step_size`` [s],
``initial`` ([vr, value] pairs), ``input_vrs``, ``inputs`` (one row per step),
``output_vrs`` and ``out`` (where the JSON list of output rows is written). Run in a
subprocess: libcosim may crash the interpreter.
"""

from __future__ import annotations

import json
import sys

from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimManipulator import CosimManipulator
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave


def run(cfg: dict) -> list[list[float]]:
    """Step the execution once per input row and return the outputs after each step."""
    execution = CosimExecution.from_step_size(step_size=round(cfg["step_size"] * 1e9))
    slave = CosimLocalSlave(fmu_path=cfg["fmu"], instance_name="plant")
    index = execution.add_local_slave(local_slave=slave)
    manipulator = CosimManipulator.create_override()
    observer = CosimObserver.create_last_value()
    if not (execution.add_manipulator(manipulator) and execution.add_observer(observer)):
        raise RuntimeError("cannot add manipulator/observer")
    for vr, value in cfg["initial"]:
        if not execution.real_initial_value(index, vr, value):
            raise RuntimeError(f"cannot set initial value of vr {vr}")
    rows = []
    for values in cfg["inputs"]:
        manipulator.slave_real_values(index, cfg["input_vrs"], values)
        if not execution.step():
            raise RuntimeError("libcosim step failed")
        rows.append(list(observer.last_real_values(index, cfg["output_vrs"])))
    return rows


def main() -> None:
    with open(sys.argv[1]) as handle:
        cfg = json.load(handle)
    with open(cfg["out"], "w") as handle:
        json.dump(run(cfg), handle)


if __name__ == "__main__":
    main()
