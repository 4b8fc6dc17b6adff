"""From a scenario and a binding to an FMU ready to instantiate: which file, which start values,
and whether the binding gives the controller every signal its message contract needs.

Built-in plants are built on demand (incrementally); a third-party FMU is used as it is.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path

from hil.binding import Binding
from hil.errors import ConfigError, Problem
from hil.fmu.plant import FmuPlant
from testbench.scenario.schema import Scenario

# Causalities whose start value a scenario may set (FMI 2.0/3.0: parameters and inputs, and
# locals/outputs that carry an exact or approximate start value, such as FMI 2.0 states).
_SETTABLE = {"parameter", "input"}
_SETTABLE_WITH_START = {"local", "output"}
REQUIRES_KEY = "controller.requires"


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


def settable(var) -> bool:
    """Whether a scenario may give this variable a start value (before initialisation)."""
    if var.variability == "constant":
        return False
    if var.causality in _SETTABLE:
        return True
    return (var.causality in _SETTABLE_WITH_START and var.start is not None
            and var.initial in ("exact", "approx", None))


def resolve_parameter(name: str, binding: Binding, model_description) -> tuple[str | None, str]:
    """A scenario parameter name (binding name or FMU variable name) -> (FMU variable, "") or
    (None, what was expected). Campaign axes over plant parameters use this too, so a sweep
    of a misspelt parameter fails before the first run."""
    by_name = {v.name: v for v in model_description.modelVariables}
    var = binding.parameters[name].var if name in binding.parameters else name
    v = by_name.get(var)
    if v is not None and settable(v):
        return var, ""
    if v is not None:
        return None, (f"a settable parameter or start value: the FMU's {var} has causality "
                      f"'{v.causality}', variability '{v.variability}'"
                      + (f", initial '{v.initial}'" if v.initial else ""))
    names = list(binding.parameters) + [n for n, x in by_name.items() if settable(x)]
    close = difflib.get_close_matches(name, names, n=3)
    hint = f" (closest: {', '.join(close)})" if close else ""
    return None, f"a parameter of the binding or the FMU{hint}"


def start_values(scenario: Scenario, binding: Binding, plant: FmuPlant) -> dict[str, float]:
    """Scenario parameters by binding name or FMU variable name -> FMU variable values.

    Also checks the controller's contract (`controller.requires`, when the scenario schema
    has it), so every problem with the plant's configuration is reported in one go."""
    out, problems = {}, []
    for key, value in scenario.plant.parameters.items():
        var, expected = resolve_parameter(key, binding, plant.md)
        if var is None:
            problems.append(Problem(str(scenario.path), f"plant.parameters.{key}", value,
                                    expected))
            continue
        out[var] = value
    problems += contract_problems(controller_requires(scenario), binding, str(scenario.path))
    if problems:
        raise ConfigError(problems)
    return out


def controller_requires(scenario: Scenario) -> tuple[str, ...]:
    """The signals the scenario's controller declares it needs (`[controller] requires`)."""
    return tuple(getattr(scenario.controller, "requires", ()) or ())


def contract_problems(required: Iterable[str], binding: Binding,
                      scenario_file: str = "") -> list[Problem]:
    """One problem per signal the controller's contract needs that the binding lacks.

    A required name is looked up among the binding's state and actuator signals (the two
    directions of the link); the problem names the binding key to add and the closest names
    the binding has."""
    have = {**{n: "state" for n in binding.state}, **{n: "actuators" for n in binding.actuators}}
    where = f" ({REQUIRES_KEY} in {scenario_file})" if scenario_file else f" ({REQUIRES_KEY})"
    problems = []
    for name in required:
        if name in have:
            continue
        close = difflib.get_close_matches(name, list(have), n=3)
        hint = f"; the binding has {', '.join(close)}" if close else ""
        problems.append(Problem(str(binding.path), f"signals.state.{name}", None,
                                f"a signal '{name}' that the controller's message contract "
                                f"needs{where}, bound to an FMU variable{hint}"))
    return problems


def check_contract(required: Iterable[str], binding: Binding, scenario_file: str = "") -> None:
    """Raise a ConfigError listing every required signal the binding does not provide."""
    problems = contract_problems(required, binding, scenario_file)
    if problems:
        raise ConfigError(problems)
