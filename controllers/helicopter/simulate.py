"""Offline closed loop: the helicopter FMU (FMPy) and a HeliController in one process.

Why: fast checks of the controllers without processes and sockets (tests, tuning); the same
plant FMU and the same make_step as a `hilbench run`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from controllers.helicopter.model import MEASURED
from controllers.helicopter.runtime import HeliController

__all__ = ["simulate"]

OUTPUTS = (*MEASURED, "dist_x", "dist_y", "dist_z")
INPUTS = ("d_lat", "d_lon", "d_col", "d_ped")


def simulate(ctrl: HeliController, fmu: Path, duration: float,
             params: dict[str, float] | None = None, start: dict[str, float] | None = None
             ) -> dict[str, np.ndarray]:
    """Run ``duration`` s at the controller's period; arrays t, outputs, commands, telemetry."""
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="heli")
    h = ctrl.h
    n = int(round(duration / h))
    rec: dict[str, list[float]] = {}
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        for k, val in {**(params or {}), **{f"{s}0": v for s, v in (start or {}).items()}}.items():
            slave.setReal([vr[k]], [val])
        slave.exitInitializationMode()
        for i in range(n):
            t = i * h
            y = dict(zip(OUTPUTS, slave.getReal([vr[k] for k in OUTPUTS]), strict=True))
            cmds, tel = ctrl.make_step(t, y)
            cmds = {k: float(np.clip(v, -1.0, 1.0)) for k, v in cmds.items()}
            slave.setReal([vr[k] for k in INPUTS], [cmds[k] for k in INPUTS])
            for k, v in {"t": t, **y, **cmds, **tel}.items():
                rec.setdefault(k, []).append(v)
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        slave.terminate()
    finally:
        slave.freeInstance()
    return {k: np.asarray(v) for k, v in rec.items()}
