"""Drive the hovercraft FMUs through fmpy with one version-neutral interface."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

STATES = ("x", "y", "psi", "u", "v", "r")
INPUTS = ("tau_u", "tau_r")


class Plant:
    """One FMU instance (FMI 2.0 or 3.0) addressed by variable name."""

    def __init__(self, unzipdir: str, version: int, name: str = "plant") -> None:
        md = read_model_description(unzipdir)
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.version = version
        kwargs = dict(
            guid=md.guid,
            unzipDirectory=unzipdir,
            instanceName=name,
            modelIdentifier=md.coSimulation.modelIdentifier,
        )
        self.fmu = FMU2Slave(**kwargs) if version == 2 else FMU3Slave(**kwargs)
        self.fmu.instantiate()
        self.time = 0.0
        self.closed = False

    def set(self, **values: float) -> None:
        vrs = [self.vr[n] for n in values]
        if self.version == 2:
            self.fmu.setReal(vrs, list(values.values()))
        else:
            self.fmu.setFloat64(vrs, list(values.values()))

    def get(self, names: Sequence[str]) -> list[float]:
        vrs = [self.vr[n] for n in names]
        return self.fmu.getReal(vrs) if self.version == 2 else self.fmu.getFloat64(vrs)

    def initialize(self, start_time: float = 0.0, **parameters: float) -> None:
        self.time = start_time
        if parameters:
            self.set(**parameters)
        if self.version == 2:
            self.fmu.setupExperiment(startTime=start_time)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=start_time)
        self.fmu.exitInitializationMode()

    def step(self, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=self.time, communicationStepSize=h)
        self.time += h

    def close(self) -> None:
        """Terminate (if possible) and free the instance; safe to call twice."""
        if self.closed:
            return
        self.closed = True
        try:
            self.fmu.terminate()
        except FMICallException:
            pass  # not initialized, or in a state where terminate is illegal
        self.fmu.freeInstance()


def extract_fmu(path: Path, into: Path) -> str:
    """Unzip an FMU into a fresh folder and return the folder."""
    return extract(str(path), unzipdir=str(into))


def run_inputs(plant: Plant, inputs: Sequence[Sequence[float]], h: float) -> list[list[float]]:
    """Set each (tau_u, tau_r), step h, record the states after each step."""
    rows = []
    for tau_u, tau_r in inputs:
        plant.set(tau_u=tau_u, tau_r=tau_r)
        plant.step(h)
        rows.append(plant.get(STATES))
    return rows


def piecewise_inputs(n_steps: int, hold: int, seed: int = 1) -> list[tuple[float, float]]:
    """Piecewise-constant (tau_u, tau_r), held for ``hold`` steps, partly beyond the limits."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform([-2.0, -2.5], [2.0, 2.5], size=(n_steps // hold + 1, 2))
    return [tuple(float(a) for a in levels[k // hold]) for k in range(n_steps)]
