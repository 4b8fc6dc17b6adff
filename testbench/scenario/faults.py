"""Scenario schema for [[actuator_faults]], [[sensor_faults]] and [[events]] (docs/faults.md).

Tables in, a hil.faults.FaultSet out, and every problem at once: each names the file, the
dotted key with its array index (`actuator_faults[1].kind`), the value and what was expected,
so a user fixes a scenario in one pass. Whether a parameter can change mid-run is only known
from the FMU, so `check_tunable` runs later, once the loop has the model description.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable, Iterator

from hil.binding import Binding, Signal
from hil.errors import Problem
from hil.faults import (
    ACTUATOR_KINDS,
    EVENT_ACTIONS,
    EVENT_GROUPS,
    SENSOR_KINDS,
    Event,
    Fault,
    FaultSet,
)
from testbench.scenario.problems import Problems, is_number

SECTIONS = ("actuator_faults", "sensor_faults", "events")
_COMMON = {"signal", "kind", "start", "end"}
# kind -> the keys it takes besides signal, kind, start and end
_KIND_KEYS = {
    "actuator_faults": {"saturation": {"limits"}, "rate_limit": {"rate"}, "bias": {"value"},
                        "gain": {"value"}, "stuck": {"value"}, "lag": {"tau_s"}},
    "sensor_faults": {"noise": {"sigma"}, "bias": {"value"}, "dropout": set(),
                      "reduced_rate": {"rate_hz"}},
}
_KINDS = {"actuator_faults": ACTUATOR_KINDS, "sensor_faults": SENSOR_KINDS}
_EVENT_KEYS = {"t", "signal", "action", "value", "duration"}
_MISSING = object()


def parse_faults(doc: dict, file: str, binding: Binding,
                 seed: int) -> tuple[FaultSet, list[Problem]]:
    """Read the three fault sections of a scenario document; absent sections mean none.

    The FaultSet holds only the entries without problems; with any problem the caller
    reports them all and does not run.
    """
    c = Problems(file)
    faults = [f for section in ("actuator_faults", "sensor_faults")
              for i, entry in _entries(c, doc, section)
              if (f := _fault(c, section, i, entry, binding)) is not None]
    events = [e for i, entry in _entries(c, doc, "events")
              if (e := _event(c, i, entry, binding)) is not None]
    return FaultSet(faults, events, seed), c.problems


def check_tunable(events: Iterable[Event], binding: Binding, model_description,
                  file: str) -> list[Problem]:
    """Events on parameters.* need a variable the FMU lets change mid-run.

    That is causality "parameter" with variability "tunable" (the same words in FMI 2.0 and
    3.0), or an input. `model_description` is fmpy's read_model_description result.
    """
    by_name = {v.name: v for v in model_description.modelVariables}
    problems = []
    for e in events:
        if e.group != "parameters":
            continue
        sig = binding.parameters.get(e.signal)
        var = by_name.get(sig.var if sig else e.var)
        key = f"events[{e.index}].signal"
        shown = f"parameters.{e.signal}"
        if var is None:
            problems.append(Problem(file, key, shown, f"a parameter bound to a variable of "
                                    f"the FMU (no variable '{e.var}')"))
        elif not (var.causality == "input" or (var.causality == "parameter"
                                              and var.variability == "tunable")):
            tunable = sorted(n for n, s in binding.parameters.items()
                             if _tunable(by_name.get(s.var)))
            problems.append(Problem(
                file, key, shown, f"a tunable parameter or an input (the FMU declares "
                f"{var.name} causality '{var.causality}', variability '{var.variability}'; "
                f"tunable in the binding: {', '.join(tunable) or 'none'})"))
    return problems


def tunable_vars(model_description) -> frozenset[str]:
    """The FMU's variables that may change during a run (tunable parameters, inputs)."""
    return frozenset(v.name for v in model_description.modelVariables if _tunable(v))


def _tunable(var) -> bool:
    return var is not None and (var.causality == "input" or (
        var.causality == "parameter" and var.variability == "tunable"))


# --- sections ----------------------------------------------------------------------------

def _entries(c: Problems, doc: dict, section: str) -> Iterator[tuple[int, dict]]:
    """(index, table) for each entry; a generator so problems come out in file order."""
    raw = doc.get(section)
    if raw is None:
        return
    if not isinstance(raw, list):
        c.bad(section, raw, f"an array of tables ([[{section}]] entries)")
        return
    for i, entry in enumerate(raw):
        if isinstance(entry, dict):
            yield i, entry
        else:
            c.bad(f"{section}[{i}]", entry, f"a table ([[{section}]] entry)")


def _fault(c: Problems, section: str, i: int, entry: dict, binding: Binding) -> Fault | None:
    key = f"{section}[{i}]"
    n0 = len(c.problems)
    kinds = _KINDS[section]
    kind = c.one_of(f"{key}.kind", entry.get("kind"), kinds)
    if kind is None:
        allowed = _COMMON.union(*_KIND_KEYS[section].values())
        for_kind = ""
    else:
        allowed = _COMMON | _KIND_KEYS[section][kind]
        for_kind = f" for kind '{kind}'"
    c.unknown(entry, allowed, key, suffix=for_kind)
    signals = binding.actuators if section == "actuator_faults" else binding.state
    what = "an actuator signal" if section == "actuator_faults" else "a state signal"
    signal = _signal(c, f"{key}.signal", entry.get("signal", _MISSING), signals, what)
    start = c.checked(entry, key, "start", "a time >= 0 s", _non_negative, default=0.0)
    end = c.checked(entry, key, "end", "a time in s after start", default=math.inf)
    if start is not None and end is not None and end <= start:
        c.bad(f"{key}.end", entry["end"], f"a time after start = {start:g} s")
    params = _kind_params(c, entry, key, kind) if kind is not None else {}
    # a missing value is always a problem: the None checks only tell the type checker
    if len(c.problems) > n0 or kind is None or start is None or end is None:
        return None
    return Fault(section, i, signal, kind, start, end, **params)


def _kind_params(c: Problems, entry: dict, key: str, kind: str) -> dict:
    """The fields one kind needs; missing or wrong ones are problems."""
    if kind == "saturation":
        return {"limits": _limits(c, entry, key)}
    if kind == "rate_limit":
        return {"rate": c.checked(entry, key, "rate", "a rate > 0 in units/s", _pos,
                                  required=True)}
    if kind == "lag":
        return {"tau": c.checked(entry, key, "tau_s", "a time constant > 0 s", _pos,
                                 required=True)}
    if kind == "noise":
        return {"sigma": c.checked(entry, key, "sigma", "a standard deviation >= 0",
                                   _non_negative, required=True)}
    if kind == "reduced_rate":
        return {"rate_hz": c.checked(entry, key, "rate_hz", "an update rate > 0 Hz", _pos,
                                     required=True)}
    if kind in ("bias", "gain"):
        return {"value": c.checked(entry, key, "value", "a number", required=True)}
    if kind == "stuck":
        return {"value": c.checked(entry, key, "value", "a number (or none: the value at "
                                   "the start)")}
    return {}


def _event(c: Problems, i: int, entry: dict, binding: Binding) -> Event | None:
    key = f"events[{i}]"
    n0 = len(c.problems)
    c.unknown(entry, _EVENT_KEYS, key)
    t = c.checked(entry, key, "t", "a time >= 0 s", _non_negative, required=True)
    action = c.one_of(f"{key}.action", entry.get("action"), EVENT_ACTIONS)
    value = c.checked(entry, key, "value", "a number", required=True)
    if action == "ramp":
        duration = c.checked(entry, key, "duration", "a ramp time > 0 s", _pos,
                             required=True)
    else:
        duration = c.checked(entry, key, "duration", "a time > 0 s (or none: to the end)",
                             _pos, default=math.inf)
    group, name, var = _event_signal(c, f"{key}.signal", entry.get("signal", _MISSING),
                                     binding)
    # a missing value is always a problem: the None checks only tell the type checker
    if (len(c.problems) > n0 or t is None or action is None or value is None
            or duration is None):
        return None
    return Event(i, t, group, name, action, value, duration, var)


def _event_signal(c: Problems, key: str, value: object,
                  binding: Binding) -> tuple[str, str, str]:
    """'group.name' -> (group, name, FMU variable); problems name the known signals."""
    if isinstance(value, str) and value.split(".", 1)[0] in EVENT_GROUPS and "." in value:
        group, name = value.split(".", 1)
        signals: dict[str, Signal] = getattr(binding, group)
        what = {"actuators": "an actuator signal", "state": "a state signal",
                "parameters": "a parameter"}[group]
        found = _signal(c, key, name, signals, what, prefix=f"{group}.")
        return group, found, signals[found].var if found else ""
    full = [f"{s.group}.{s.name}" for s in binding.all_signals()]
    close = []
    if isinstance(value, str):
        bare = value.rsplit(".", 1)[-1]
        close = [n for n in full if n.endswith(f".{bare}")]
        close += [n for n in difflib.get_close_matches(value, full, n=3) if n not in close]
    hint = f" (closest: {', '.join(close)})" if close else ""
    c.bad(key, None if value is _MISSING else value, 'group.name, e.g. "actuators.tau_u", '
          f"with group one of {list(EVENT_GROUPS)}{hint}")
    return "", "", ""


def _signal(c: Problems, key: str, value: object, signals: dict[str, Signal], what: str,
            prefix: str = "") -> str:
    """A signal name of the binding; an unknown one lists the names, closest first."""
    if isinstance(value, str) and value in signals:
        return value
    names = sorted(signals)
    shown = [prefix + n for n in names]
    known = f"one of {shown}" if names else "none: the binding declares no such signals"
    close = difflib.get_close_matches(value, names, n=3) if isinstance(value, str) else []
    hint = f" (closest: {', '.join(prefix + n for n in close)})" if close else ""
    found = prefix + value if isinstance(value, str) else value
    c.bad(key, None if value is _MISSING else found, f"{what} of the binding, {known}{hint}")
    return ""


def _pos(v: float) -> bool:
    return v > 0


def _non_negative(v: float) -> bool:
    return v >= 0


def _limits(c: Problems, entry: dict, key: str) -> tuple[float, float]:
    v = entry.get("limits", _MISSING)
    good = isinstance(v, list) and len(v) == 2 and all(is_number(x) for x in v)
    if not good:
        c.bad(f"{key}.limits", None if v is _MISSING else v, "[min, max], two numbers")
        return (-math.inf, math.inf)
    if v[0] > v[1]:
        c.bad(f"{key}.limits", v, "[min, max] with min <= max")
    return (float(v[0]), float(v[1]))
