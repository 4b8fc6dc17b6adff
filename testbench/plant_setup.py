"""From a scenario and a binding to an FMU ready to instantiate: which file, which start values.

Built-in plants are built on demand (incrementally); a third-party FMU is used as it is.
"""

from __future__ import annotations

import difflib
from pathlib import Path

from hil.binding import Binding
from hil.errors import ConfigError, Problem
from hil.plant import FmuPlant
from testbench.config import Scenario


def resolve_fmu(binding: Binding, fmi_version: int | None) -> Path:
    """A third-party .fmu path, or a built-in plant built on demand (incrementally)."""
    path = binding.fmu_path()
    if path is not None:
        if not path.exists():
            raise ConfigError([Problem(str(binding.path), "fmu", binding.fmu,
                                       "an existing .fmu file")])
        return path
    from fmus.build import builtin_plants, ensure_fmu

    if binding.fmu not in builtin_plants():
        raise ConfigError([Problem(str(binding.path), "fmu", binding.fmu,
                                   f"a path to a .fmu or a built-in plant {builtin_plants()}")])
    return ensure_fmu(binding.fmu, fmi_version or binding.fmi_version)


def start_values(scenario: Scenario, binding: Binding, plant: FmuPlant) -> dict[str, float]:
    """Scenario parameters by binding name or FMU variable name -> FMU variable values."""
    by_name = {v.name: v for v in plant.md.modelVariables}
    out, problems = {}, []
    for key, value in scenario.plant.parameters.items():
        var = binding.parameters[key].var if key in binding.parameters else key
        v = by_name.get(var)
        if v is None or v.causality not in ("parameter", "input"):
            close = difflib.get_close_matches(key, list(binding.parameters) + [
                n for n, x in by_name.items() if x.causality == "parameter"], n=3)
            hint = f" (closest: {', '.join(close)})" if close else ""
            problems.append(Problem(str(scenario.path), f"plant.parameters.{key}", value,
                                    f"a parameter of the binding or the FMU{hint}"))
            continue
        out[var] = value
    if problems:
        raise ConfigError(problems)
    return out
