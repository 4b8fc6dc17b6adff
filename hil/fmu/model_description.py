"""Reading an FMU's modelDescription.xml and checking a binding against it, before any
binary is loaded: every problem names the file, the variable and what was expected."""

from __future__ import annotations

import difflib
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import fmpy
from fmpy import read_model_description

from hil.binding_types import Binding
from hil.errors import ConfigError, FmuError, Problem

if TYPE_CHECKING:  # fmpy ships no type information: to mypy these names are Any
    from fmpy.model_description import ModelDescription, ModelVariable

REAL_TYPES = ("Real", "Float64", "Float32")
_CAUSALITY = {
    "state": {"output", "local"},
    "actuators": {"input"},
    "parameters": {"parameter", "input"},
}


def variable_unit(var: ModelVariable) -> str:
    """A variable's unit, from the variable or its declared type ('' when it has none)."""
    unit = var.unit
    if unit is None and var.declaredType is not None:
        unit = var.declaredType.unit
    return unit or ""


def open_model_description(path: str | Path) -> tuple[ModelDescription, list[str]]:
    """Read an FMU's modelDescription.xml, or say precisely why it cannot be read.

    Returns (model_description, warnings): a description that fails fmpy's schema check but
    still parses is used (exporters often omit unit definitions), the problems kept as
    warnings.
    """
    path = Path(path)
    if not path.is_file():
        raise FmuError(f"{path}: no such FMU file")
    if not zipfile.is_zipfile(path):
        raise FmuError(f"{path}: not an FMU (an FMU is a zip archive; this file is not one)")
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    except (zipfile.BadZipFile, OSError) as exc:
        raise FmuError(f"{path}: not an FMU: {exc}") from None
    if "modelDescription.xml" not in names:
        raise FmuError(f"{path}: not an FMU: the archive has no modelDescription.xml at its "
                       "top level")
    from fmpy.model_description import ValidationError
    from lxml import etree

    warnings: list[str] = []
    try:
        md = read_model_description(str(path), validate=True)
    except ValidationError as exc:
        warnings = [f"modelDescription.xml: {p}" for p in exc.problems]
        md = None
    except etree.XMLSyntaxError as exc:
        raise FmuError(f"{path}: modelDescription.xml does not parse: {exc}") from None
    except Exception as exc:
        raise FmuError(f"{path}: modelDescription.xml is not valid: {exc}") from None
    if md is None:
        try:
            md = read_model_description(str(path), validate=False)
        except Exception as exc:
            raise FmuError(f"{path}: modelDescription.xml is not valid: {exc}") from None
    if md.coSimulation is None and md.modelExchange is None:
        raise FmuError(f"{path}: modelDescription.xml declares neither CoSimulation nor "
                       "ModelExchange")
    return md, warnings


def fmi_major(md: ModelDescription) -> int:
    return int(str(md.fmiVersion).split(".")[0])


def binary_path(md: ModelDescription, kind: str) -> str:
    """Where this machine's shared library must sit inside the FMU for `kind` (cs | me)."""
    iface = md.coSimulation if kind == "cs" else md.modelExchange
    platform = fmpy.platform if fmi_major(md) == 2 else fmpy.platform_tuple
    return f"binaries/{platform}/{iface.modelIdentifier}{fmpy.sharedLibraryExtension}"


def check_platform_binary(path: Path, md: ModelDescription, kind: str) -> None:
    """A missing binary for this machine is a load error, said before any instantiation."""
    want = binary_path(md, kind)
    with zipfile.ZipFile(path) as z:
        names = z.namelist()
    if want in names:
        return
    have = sorted({"/".join(n.split("/")[:2]) for n in names
                   if n.startswith("binaries/") and n.count("/") >= 2 and not n.endswith("/")})
    has_sources = any(n.startswith("sources/") for n in names)
    hint = (f"; it has {', '.join(have)}" if have else "; it has no binaries at all")
    if has_sources:
        hint += " (it ships sources/: compile them for this platform, e.g. with fmpy's "\
                "build_platform_binary)"
    raise FmuError(f"{path.name}: no platform binary for this machine: {want} is missing{hint}")


def choose_interface(binding: Binding, md: ModelDescription) -> str:
    """cs or me, from the binding's solver.interface and what the FMU has."""
    have = [k for k, iface in (("cs", md.coSimulation), ("me", md.modelExchange)) if iface]
    want = binding.solver.interface
    if want == "auto":
        return have[0]
    if want not in have:
        raise ConfigError([Problem(str(binding.path), "solver.interface", want,
                                   f"an interface the FMU has: {have}")])
    return want


def check_binding(binding: Binding, model_description: ModelDescription) -> None:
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
        elif sig.group == "parameters" and var.variability == "constant":
            problems.append(Problem(file, key, sig.var, "a settable variable, the FMU "
                                    "declares it constant"))
        if var.type not in REAL_TYPES and sig.group != "parameters":
            problems.append(Problem(file, key, sig.var, f"a real variable, the FMU declares "
                                    f"{var.type}"))
        unit = variable_unit(var)
        if sig.unit and unit and sig.unit != unit:
            problems.append(Problem(file, f"signals.{sig.group}.{sig.name}.unit", sig.unit,
                                    f"the FMU's unit '{unit}' for {sig.var}"))
    if problems:
        raise ConfigError(problems)
