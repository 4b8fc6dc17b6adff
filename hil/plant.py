"""A plant FMU behind one version-neutral object: the loop never branches on the FMI version."""

from __future__ import annotations

import difflib
import math
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from fmpy import extract, read_model_description

from hil.binding import Binding, Signal
from hil.errors import ConfigError, FmuError, Problem

_CAUSALITY = {
    "state": {"output", "local"},
    "actuators": {"input"},
    "parameters": {"parameter", "input"},
}


@dataclass(frozen=True)
class StepResult:
    ok: bool
    t: float


def check_binding(binding: Binding, model_description) -> None:
    """Match every bound signal against the FMU's variables; report all mismatches at once."""
    by_name = {v.name: v for v in model_description.modelVariables}
    problems: list[Problem] = []
    file = str(binding.path)
    for sig in binding.all_signals():
        key = f"signals.{sig.group}.{sig.name}.var"
        var = by_name.get(sig.var)
        if var is None:
            close = difflib.get_close_matches(sig.var, list(by_name), n=3)
            hint = f" (closest: {', '.join(close)})" if close else ""
            problems.append(Problem(file, key, sig.var, f"a variable of the FMU{hint}"))
            continue
        if var.causality not in _CAUSALITY[sig.group]:
            problems.append(Problem(file, key, sig.var, f"a variable with causality in "
                                    f"{sorted(_CAUSALITY[sig.group])}, the FMU declares "
                                    f"'{var.causality}'"))
        if var.type not in ("Real", "Float64", "Float32"):
            problems.append(Problem(file, key, sig.var, f"a real variable, the FMU declares "
                                    f"{var.type}"))
        unit = var.declaredType.unit if var.unit is None and var.declaredType else var.unit
        if sig.unit and unit and sig.unit != unit:
            problems.append(Problem(file, f"signals.{sig.group}.{sig.name}.unit", sig.unit,
                                    f"the FMU's unit '{unit}' for {sig.var}"))
    if problems:
        raise ConfigError(problems)


class FmuPlant:
    """Instantiate, initialise and step one co-simulation FMU through its binding."""

    def __init__(self, fmu_path: Path, binding: Binding, instance_name: str = "plant") -> None:
        self.fmu_path = Path(fmu_path)
        self.binding = binding
        try:
            self.md = read_model_description(str(self.fmu_path))
        except Exception as exc:
            raise FmuError(f"{self.fmu_path}: cannot read modelDescription.xml: {exc}") from exc
        if self.md.coSimulation is None:
            raise FmuError(f"{self.fmu_path}: no co-simulation interface (model exchange comes "
                           "with the bring-your-own-plant work)")
        check_binding(binding, self.md)
        self.version = int(self.md.fmiVersion.split(".")[0])
        self._vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self._dir = tempfile.mkdtemp(prefix="hilbench-fmu-")
        self._fmu = None
        self._instance_name = instance_name
        self._state_sigs = list(binding.state.values())
        self._state_vrs = [self._vr[s.var] for s in self._state_sigs]
        self.t = 0.0

    @property
    def model_description_xml(self) -> bytes:
        import zipfile

        with zipfile.ZipFile(self.fmu_path) as z:
            return z.read("modelDescription.xml")

    def vr(self, var: str) -> int:
        try:
            return self._vr[var]
        except KeyError:
            raise FmuError(f"{self.fmu_path}: no variable '{var}'") from None

    def setup(self, start_values: dict[str, float], t0: float = 0.0) -> None:
        """Instantiate and initialise; `start_values` are FMU variable names -> values."""
        extract(str(self.fmu_path), unzipdir=self._dir)
        ident = self.md.coSimulation.modelIdentifier
        kwargs = dict(guid=self.md.guid, unzipDirectory=self._dir, modelIdentifier=ident,
                      instanceName=self._instance_name)
        if self.version == 2:
            from fmpy.fmi2 import FMU2Slave
            self._fmu = FMU2Slave(**kwargs)
            self._call("instantiate", self._fmu.instantiate)
            self._call("setupExperiment", self._fmu.setupExperiment, startTime=t0)
            self._call("enterInitializationMode", self._fmu.enterInitializationMode)
            self._set = self._fmu.setReal
            self._get = self._fmu.getReal
        else:
            from fmpy.fmi3 import FMU3Slave
            self._fmu = FMU3Slave(**kwargs)
            self._call("instantiate", self._fmu.instantiate)
            self._call("enterInitializationMode", self._fmu.enterInitializationMode,
                       startTime=t0)
            self._set = self._fmu.setFloat64
            self._get = self._fmu.getFloat64
        self.set_values(start_values)
        self._call("exitInitializationMode", self._fmu.exitInitializationMode)
        self.t = t0

    def _call(self, name: str, fn, *args, **kwargs):
        """The one chokepoint for FMU calls: a failure names the FMU and the function."""
        try:
            return fn(*args, **kwargs)
        except Exception as exc:
            raise FmuError(f"{self.fmu_path.name}: {name} failed: {exc}") from exc

    def set_values(self, values: dict[str, float]) -> None:
        """Set FMU variables by name (inputs, tunable parameters, or start values in init)."""
        if not values:
            return
        names = list(values)
        self._call("set", self._set, [self.vr(n) for n in names],
                   [float(values[n]) for n in names])

    def set_actuators(self, values: dict[Signal, float]) -> None:
        self._call("set", self._set, [self._vr[s.var] for s in values],
                   [float(v) for v in values.values()])

    def get_values(self, names: list[str]) -> list[float]:
        return list(self._call("get", self._get, [self.vr(n) for n in names]))

    def read_state(self) -> dict[str, float]:
        """The bound state signals (signal name -> value); NaN or Inf is an FMU error."""
        values = self._call("get", self._get, self._state_vrs)
        out = {}
        for sig, val in zip(self._state_sigs, values, strict=True):
            if not math.isfinite(val):
                raise FmuError(f"{self.fmu_path.name}: output {sig.var} is {val} at "
                               f"t = {self.t:.6f} s")
            out[sig.name] = val
        return out

    def do_step(self, t: float, h: float) -> None:
        result = self._call("doStep", self._fmu.doStep, currentCommunicationPoint=t,
                            communicationStepSize=h)
        if self.version == 3 and result[1]:
            raise FmuError(f"{self.fmu_path.name}: doStep asked to terminate at t = {t}")
        self.t = t + h

    def close(self) -> None:
        """Terminate and free; safe to call twice."""
        fmu, self._fmu = self._fmu, None
        if fmu is not None:
            try:
                fmu.terminate()
            finally:
                fmu.freeInstance()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> FmuPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
