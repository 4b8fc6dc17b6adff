"""What an FMU offers, before anyone writes a binding for it: `hilbench inspect FMU`.

One data structure (`inspect_fmu`, plain JSON-able dicts) feeds the table, the JSON output and
the binding template, so the three never disagree.
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import attrs

from hil.fmu.model_description import (
    binary_path,
    fmi_major,
    open_model_description,
    variable_unit,
)

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _capabilities(iface) -> dict:
    """Every flag and number the interface declares (its modelIdentifier aside)."""
    out = {}
    for f in attrs.fields(type(iface)):
        if f.name in ("modelIdentifier",):
            continue
        value = getattr(iface, f.name)
        if isinstance(value, bool | int | float) or value is None:
            out[f.name] = value
    return out


def _float_or_none(value):
    try:
        return float(value) if value is not None else None
    except (TypeError, ValueError):
        return value


def inspect_fmu(path: str | Path) -> dict:
    """The FMU's identity, interfaces, capabilities, default experiment and variables."""
    path = Path(path)
    md, warnings = open_model_description(path)
    kinds = {}
    for kind, iface in (("cs", md.coSimulation), ("me", md.modelExchange)):
        if iface is not None:
            kinds[kind] = {"model_identifier": iface.modelIdentifier,
                           "binary": binary_path(md, kind),
                           "capabilities": _capabilities(iface)}
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    for info in kinds.values():
        info["binary_present"] = info["binary"] in names
    platforms = sorted({n.split("/")[1] for n in names
                        if n.startswith("binaries/") and n.count("/") >= 2
                        and not n.endswith("/")})
    de = md.defaultExperiment
    experiment = None
    if de is not None:
        experiment = {k: _float_or_none(getattr(de, k))
                      for k in ("startTime", "stopTime", "tolerance", "stepSize")}
    states = {getattr(v.derivative, "name", None) for v in md.modelVariables
              if getattr(v, "derivative", None) is not None}
    variables = []
    for v in md.modelVariables:
        variables.append({
            "name": v.name, "value_reference": v.valueReference, "causality": v.causality,
            "variability": v.variability, "initial": v.initial, "type": v.type,
            "unit": variable_unit(v), "start": v.start, "min": getattr(v, "min", None),
            "max": getattr(v, "max", None), "description": v.description or "",
            "continuous_state": v.name in states,
        })
    return {
        "file": str(path), "fmi_version": md.fmiVersion, "fmi_major": fmi_major(md),
        "model_name": md.modelName, "description": md.description or "",
        "generation_tool": md.generationTool or "", "guid": md.guid,
        "kinds": list(kinds), "interfaces": kinds, "platforms": platforms,
        "has_sources": any(n.startswith("sources/") for n in names),
        "default_experiment": experiment,
        "number_of_continuous_states": md.numberOfContinuousStates,
        "number_of_event_indicators": md.numberOfEventIndicators,
        "variables": variables, "warnings": warnings,
    }


def _cell(value) -> str:
    if value is None or value == "":
        return "-"
    return str(value)


def format_table(info: dict, causalities: set[str] | None = None) -> str:
    """A readable summary and one row per variable (optionally only some causalities)."""
    lines = [
        f"FMU              {info['file']}",
        f"model            {info['model_name']}  (FMI {info['fmi_version']}, "
        f"{info['generation_tool'] or 'unknown tool'})",
    ]
    if info["description"]:
        lines.append(f"description      {info['description']}")
    for kind, iface in info["interfaces"].items():
        label = {"cs": "co-simulation", "me": "model exchange"}[kind]
        flags = [k for k, v in iface["capabilities"].items() if v is True]
        numbers = [f"{k}={v}" for k, v in iface["capabilities"].items()
                   if v not in (True, False, None, 0)]
        present = "present" if iface["binary_present"] else "MISSING"
        lines.append(f"{label:<15}{iface['model_identifier']}; binary {iface['binary']} "
                     f"({present})")
        if flags or numbers:
            lines.append(f"{'':15}{', '.join(flags + numbers)}")
    lines.append(f"platforms        {', '.join(info['platforms']) or '-'}"
                 + ("  (+ sources)" if info["has_sources"] else ""))
    de = info["default_experiment"]
    if de:
        lines.append("experiment     " + ", ".join(f"{k}={v}" for k, v in de.items()
                                                 if v is not None))
    lines.append(f"states           {info['number_of_continuous_states']} continuous, "
                 f"{info['number_of_event_indicators']} event indicators")
    for w in info["warnings"]:
        lines.append(f"warning          {w}")
    rows = [("name", "causality", "variability", "type", "unit", "start", "description")]
    for v in info["variables"]:
        if causalities and v["causality"] not in causalities:
            continue
        rows.append((v["name"], _cell(v["causality"]), _cell(v["variability"]), _cell(v["type"]),
                     _cell(v["unit"]), _cell(v["start"]), v["description"]))
    widths = [max(len(r[i]) for r in rows) for i in range(6)]
    lines.append("")
    for i, r in enumerate(rows):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r[:6], widths, strict=True))
                     + "  " + r[6])
        if i == 0:
            lines.append("  ".join("-" * w for w in widths) + "  " + "-" * 11)
    return "\n".join(line.rstrip() for line in lines)


def _key(name: str) -> str:
    """A TOML key for a variable name (structured names like `a.b[1]` need quotes)."""
    return name if _BARE_KEY.match(name) else '"' + name.replace('"', '\\"') + '"'


def _toml_str(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _notes(v: dict) -> str:
    parts = [v["description"]] if v["description"] else []
    if v["start"] is not None:
        parts.append(f"start {v['start']}")
    if v["min"] is not None or v["max"] is not None:
        parts.append(f"range [{_cell(v['min'])}, {_cell(v['max'])}]")
    return "; ".join(parts)


def _comment(v: dict) -> str:
    notes = _notes(v)
    return f"  # {notes}" if notes else ""


def binding_template(info: dict, fmu_ref: str | None = None) -> str:
    """A starter binding: every output and input bound under its own name, every parameter
    listed (commented out), each with the FMU's description, unit and start value.

    It loads and matches the FMU as written; what is left to the user is renaming signals to
    the names the controller's contract speaks (ODOMETRY: x y z phi theta psi u v w p q r) and
    choosing actuator scales and limits."""
    fmu_ref = fmu_ref or info["file"]
    real = ("Real", "Float64", "Float32")
    var = info["variables"]
    outputs = [v for v in var if v["causality"] == "output" and v["type"] in real]
    inputs = [v for v in var if v["causality"] == "input" and v["type"] in real]
    params = [v for v in var if v["causality"] == "parameter"]
    kinds = info["kinds"]
    lines = [
        f"# Binding for {info['model_name']} (FMI {info['fmi_version']}, "
        f"{', '.join(kinds)}), written by `hilbench inspect --binding-template`.",
        "# Rename each signal (the key on the left) to the name the controller's message",
        "# contract uses; keep `var` = the FMU's variable. Units must match the FMU's.",
        f"fmu = {_toml_str(fmu_ref)}",
        f"fmi_version = {info['fmi_major']}",
        'vehicle = "generic"          # HEARTBEAT MAV_TYPE, e.g. "surface_boat"',
        "",
    ]
    if "me" in kinds:
        prefer = "cs" if "cs" in kinds else "me"
        tol = (info["default_experiment"] or {}).get("tolerance")
        lines += [
            "[solver]                     # used when the FMU runs as model exchange",
            f'interface = "{prefer}"           # auto | cs | me',
            'method = "cvode"             # cvode | rk4 | euler',
            f"rtol = {tol or 1e-6}",
            "# step = 0.001               # fixed step (rk4, euler) or max step (cvode), s",
            'hold = "zoh"                 # inputs held between communication points',
            "",
        ]
    lines.append("[signals.state]              # FMU outputs -> ODOMETRY fields")
    if not outputs:
        lines.append("# (the FMU declares no real outputs; states with causality 'local' "
                     "may be bound too)")
    for v in outputs:
        unit = f', unit = {_toml_str(v["unit"])}' if v["unit"] else ""
        lines.append(f"{_key(v['name'])} = {{ var = {_toml_str(v['name'])}{unit} }}"
                     f"{_comment(v)}")
    for v in var:
        if v["continuous_state"] and v["causality"] == "local":
            unit = f', unit = {_toml_str(v["unit"])}' if v["unit"] else ""
            lines.append(f"# {_key(v['name'])} = {{ var = {_toml_str(v['name'])}{unit} }}"
                         f"  # continuous state (local){'; ' + _notes(v) if _notes(v) else ''}")
    lines += ["", "[signals.actuators]           # HIL_ACTUATOR_CONTROLS.controls[channel] "
              "(-1..1) * scale, clipped to limits"]
    if not inputs:
        lines.append("# (the FMU declares no real inputs)")
    for channel, v in enumerate(inputs[:16]):
        unit = f', unit = {_toml_str(v["unit"])}' if v["unit"] else ""
        lo = v["min"] if v["min"] is not None else -1.0
        hi = v["max"] if v["max"] is not None else 1.0
        scale = max(abs(float(lo)), abs(float(hi))) or 1.0
        lines.append(f"{_key(v['name'])} = {{ var = {_toml_str(v['name'])}{unit}, "
                     f"channel = {channel}, scale = {scale}, limits = [{float(lo)}, "
                     f"{float(hi)}] }}{_comment(v)}")
    lines += ["", "[signals.parameters]          # names a scenario may set in "
              "[plant.parameters] (uncomment to use)"]
    for v in params:
        lines.append(f"# {_key(v['name'])} = {{ var = {_toml_str(v['name'])} }}"
                     f"  # {'; '.join(filter(None, [v['variability'], _notes(v)]))}")
    return "\n".join(lines) + "\n"
