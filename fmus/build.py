"""Build the built-in plant FMUs (FMI 2.0 and FMI 3.0 co-simulation) from C sources.

A plant is a folder ``fmus/<name>/`` with ``params.toml`` (parameters and initial state,
the single source of the numbers), ``variables.toml`` (states, inputs, locals) and
``model.c`` (the right-hand side). The shared FMI layer is ``fmus/shell/``. The build
generates ``config.h`` and ``modelDescription.xml``, compiles with gcc and zips the FMU to
``fmus/_build/fmi<V>/<name>.fmu``. A content hash of every input is stored beside the FMU
(``<name>.fmu.sha256``); the FMU is rebuilt only when the hash changes.

Command line: ``python -m fmus.build [NAME ...] [--fmi 2 3] [--force]``.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import fmpy

from hil.errors import FmuBuildError

FMUS_DIR = Path(__file__).resolve().parent
SHELL_DIR = FMUS_DIR / "shell"
BUILD_DIR = FMUS_DIR / "_build"
FMI_HEADER_DIR = Path(fmpy.__file__).resolve().parent / "c-code"

CC = "gcc"
CFLAGS = ("-shared", "-fPIC", "-O2", "-fvisibility=hidden")
LIBS = ("-lm",)
SHELL_SOURCES = ("core.c", "solver.c")
SHELL_HEADERS = ("core.h", "model.h")
FMI_HEADERS = {
    2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
    3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"),
}
PLATFORM = {2: "linux64", 3: "x86_64-linux"}
H_INT_DEFAULT = 0.001
GENERATION_TOOL = "hilbench fmus/build.py"

# Base-unit exponents (kg, m, s, rad) of the unit atoms used in the toml files.
UNIT_ATOMS: dict[str, dict[str, int]] = {
    "kg": {"kg": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
}
BASE_UNIT_ORDER = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
KINDS = ("VK_INDEPENDENT", "VK_STATE", "VK_INPUT", "VK_FIXED", "VK_TUNABLE", "VK_LOCAL")
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class Variable:
    """One scalar float64 variable of the FMU; the value reference is its list index."""

    name: str
    kind: str  # one of KINDS without the VK_ prefix, lower case
    unit: str
    description: str
    start: float | None = None


@dataclass(frozen=True)
class Plant:
    """Everything the generators need about one plant."""

    name: str
    folder: Path
    variables: tuple[Variable, ...]
    states: tuple[str, ...]
    experiment: dict[str, float]
    description: str


# ---------------------------------------------------------------- plants and variables


def builtin_plants(plants_dir: Path = FMUS_DIR) -> list[str]:
    """Names of the plant folders (those with params.toml, variables.toml and model.c)."""
    return sorted(p.name for p in plants_dir.iterdir() if _is_plant(p))


def _is_plant(folder: Path) -> bool:
    needed = ("params.toml", "variables.toml", "model.c")
    return folder.is_dir() and all((folder / f).is_file() for f in needed)


def plant_dir(name: str, plants_dir: Path = FMUS_DIR) -> Path:
    """Folder of the plant ``name``; raises FmuBuildError if it is not a plant."""
    folder = plants_dir / name
    if not _is_plant(folder):
        raise FmuBuildError(f"{folder}: not a plant (needs params.toml, variables.toml, model.c)")
    return folder


def _read_toml(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise FmuBuildError(f"{path}: {exc}") from exc


def _parameters(params: dict, path: Path) -> list[Variable]:
    out = []
    for name, entry in params.get("parameters", {}).items():
        try:
            kind = "tunable" if entry.get("variability", "fixed") == "tunable" else "fixed"
            out.append(
                Variable(name, kind, entry["unit"], entry["description"], float(entry["value"]))
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise FmuBuildError(f"{path}: parameter {name!r}: bad or missing {exc}") from exc
        if not math.isfinite(out[-1].start or 0.0):
            raise FmuBuildError(f"{path}: parameter {name!r} must be finite")
    return out


def _initial_parameters(states: dict, initial: dict, path: Path) -> list[Variable]:
    out = []
    for name, entry in states.items():
        if name not in initial:
            raise FmuBuildError(f"{path}: [initial] has no value for state {name!r}")
        desc = f"initial value of {name}: {entry['description']}"
        out.append(Variable(f"{name}0", "fixed", entry["unit"], desc, float(initial[name])))
    return out


def _spec_variables(spec: dict, path: Path) -> tuple[list[Variable], ...]:
    """States, inputs, derivative locals and model locals from variables.toml."""
    try:
        states, inputs = spec.get("states", {}), spec.get("inputs", {})
        return (
            [Variable(n, "state", e["unit"], e["description"]) for n, e in states.items()],
            [Variable(n, "input", e["unit"], e["description"], 0.0) for n, e in inputs.items()],
            [
                Variable(f"der_{n}", "local", e["der_unit"], f"time derivative of {n}")
                for n, e in states.items()
            ],
            [
                Variable(n, "local", e["unit"], e["description"])
                for n, e in spec.get("locals", {}).items()
            ],
        )
    except (KeyError, TypeError, AttributeError) as exc:
        raise FmuBuildError(f"{path}: missing or bad entry {exc}") from exc


def _experiment(model: dict) -> dict[str, float]:
    defaults = {"start_time": 0.0, "stop_time": 10.0, "step_size": 0.01}
    return {k: float(model.get(k, d)) for k, d in defaults.items()}


def load_plant(folder: Path) -> Plant:
    """Read params.toml and variables.toml of a plant folder into a Plant."""
    params_path, spec_path = folder / "params.toml", folder / "variables.toml"
    params, spec = _read_toml(params_path), _read_toml(spec_path)
    states, inputs, ders, locals_ = _spec_variables(spec, spec_path)
    variables = [Variable("time", "independent", "s", "simulation time"), *states, *inputs]
    variables += _parameters(params, params_path)
    variables += _initial_parameters(spec["states"], params.get("initial", {}), params_path)
    variables.append(Variable("h_int", "fixed", "s", "internal RK4 step", H_INT_DEFAULT))
    model = spec.get("model", {})
    plant = Plant(
        name=folder.name,
        folder=folder,
        variables=tuple(variables + ders + locals_),
        states=tuple(v.name for v in states),
        experiment=_experiment(model),
        description=model.get("description", folder.name),
    )
    _check_names(plant)
    return plant


def _check_names(plant: Plant) -> None:
    names = [v.name for v in plant.variables]
    bad = [n for n in names if not _IDENTIFIER.match(n)]
    dup = sorted({n for n in names if names.count(n) > 1})
    if bad or dup or not _IDENTIFIER.match(plant.name):
        raise FmuBuildError(f"{plant.folder}: invalid names {bad}, duplicates {dup}")


def value_references(plant: Plant) -> dict[str, int]:
    """Map variable name -> value reference."""
    return {v.name: vr for vr, v in enumerate(plant.variables)}


# ---------------------------------------------------------------- units


def parse_unit(unit: str) -> dict[str, int]:
    """Base-unit exponents of a unit like ``N.s2/m2`` (``1`` is dimensionless)."""
    exponents: dict[str, int] = {}
    numerator, _, denominator = unit.partition("/")
    for sign, part in ((1, numerator), (-1, denominator)):
        for factor in filter(None, part.split(".")):
            _add_factor(exponents, factor, sign, unit)
    return {k: e for k, e in exponents.items() if e != 0}


def _add_factor(exponents: dict[str, int], factor: str, sign: int, unit: str) -> None:
    if factor == "1":
        return
    match = re.fullmatch(r"([A-Za-z]+)(-?\d*)", factor)
    if not match or match.group(1) not in UNIT_ATOMS:
        raise FmuBuildError(f"unknown unit {unit!r} (factor {factor!r})")
    power = sign * int(match.group(2) or 1)
    for base, exp in UNIT_ATOMS[match.group(1)].items():
        exponents[base] = exponents.get(base, 0) + power * exp


def _unit_definitions(plant: Plant) -> ET.Element:
    element = ET.Element("UnitDefinitions")
    for unit in sorted({v.unit for v in plant.variables}):
        exps = parse_unit(unit)
        base = {k: str(exps[k]) for k in BASE_UNIT_ORDER if k in exps}
        ET.SubElement(ET.SubElement(element, "Unit", name=unit), "BaseUnit", base)
    return element


# ---------------------------------------------------------------- generated files


def instantiation_token(input_hash: str) -> str:
    """GUID / instantiation token derived from the content hash of the plant's inputs."""
    return "{" + str(uuid.UUID(input_hash[:32])) + "}"


def config_header(plant: Plant, token: str) -> str:
    """The generated config.h: value references, state indices, start values, kinds."""
    head = [
        "/* Generated by fmus/build.py from params.toml and variables.toml. Do not edit. */",
        "#ifndef HILBENCH_CONFIG_H",
        "#define HILBENCH_CONFIG_H",
        f"#define MODEL_IDENTIFIER {plant.name}",
        f'#define MODEL_IDENTIFIER_STR "{plant.name}"',
        f'#define INSTANTIATION_TOKEN "{token}"',
        f"#define N_VARIABLES {len(plant.variables)}",
        f"#define N_STATES {len(plant.states)}",
        "#define VR_H_INT vr_h_int",
    ]
    return "\n".join([*head, *_config_enums(plant), *_config_tables(plant), "#endif", ""])


def _config_enums(plant: Plant) -> list[str]:
    vrs = [f"    vr_{n} = {vr}," for n, vr in value_references(plant).items()]
    ixs = [f"    ix_{n} = {i}," for i, n in enumerate(plant.states)]
    return ["enum {", *vrs, "};", "enum {", *ixs, "};"]


def _config_tables(plant: Plant) -> list[str]:
    return [
        _c_list("STATE_VRS", [f"vr_{s}" for s in plant.states]),
        _c_list("STATE_START_VRS", [f"vr_{s}0" for s in plant.states]),
        _c_list("DERIVATIVE_VRS", [f"vr_der_{s}" for s in plant.states]),
        _c_list("START_VALUES", [repr(v.start or 0.0) for v in plant.variables]),
        _c_list("VARIABLE_KINDS", [f"VK_{v.kind.upper()}" for v in plant.variables]),
        _c_list("VARIABLE_NAMES", [f'"{v.name}"' for v in plant.variables]),
    ]


def _c_list(macro: str, items: list[str]) -> str:
    return f"#define {macro} {{ " + ", ".join(items) + " }"


_ATTRS = {
    "independent": {"causality": "independent", "variability": "continuous"},
    "state": {"causality": "output", "variability": "continuous", "initial": "calculated"},
    "input": {"causality": "input", "variability": "continuous"},
    "fixed": {"causality": "parameter", "variability": "fixed", "initial": "exact"},
    "tunable": {"causality": "parameter", "variability": "tunable", "initial": "exact"},
    "local": {"causality": "local", "variability": "continuous", "initial": "calculated"},
}
_CS_FMI2 = {
    "canHandleVariableCommunicationStepSize": "true",
    "canNotUseMemoryManagementFunctions": "true",
    "canGetAndSetFMUstate": "false",
    "canSerializeFMUstate": "false",
}
_CS_FMI3 = {
    "canHandleVariableCommunicationStepSize": "true",
    "canGetAndSetFMUState": "false",
    "canSerializeFMUState": "false",
    "hasEventMode": "false",
    "providesIntermediateUpdate": "false",
    "canReturnEarlyAfterIntermediateUpdate": "false",
}


def _xml_text(root: ET.Element) -> str:
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, "unicode") + "\n"


def _root(plant: Plant, version: int, token: str) -> ET.Element:
    token_attr = "guid" if version == 2 else "instantiationToken"
    attrs = {"fmiVersion": f"{version}.0", "modelName": plant.name, token_attr: token}
    attrs |= {"description": plant.description, "generationTool": GENERATION_TOOL}
    return ET.Element("fmiModelDescription", attrs | {"variableNamingConvention": "flat"})


def _common_sections(root: ET.Element, plant: Plant) -> None:
    root.append(_unit_definitions(plant))
    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(cats, "Category", name="logEvents", description="informational messages")
    ET.SubElement(cats, "Category", name="logStatusError", description="errors")
    exp = {k: repr(v) for k, v in plant.experiment.items()}
    ET.SubElement(
        root,
        "DefaultExperiment",
        startTime=exp["start_time"],
        stopTime=exp["stop_time"],
        stepSize=exp["step_size"],
    )


def _variable_attrs(vr: int, var: Variable) -> dict[str, str]:
    attrs = {"name": var.name, "valueReference": str(vr), "description": var.description}
    return attrs | _ATTRS[var.kind]


def _start(var: Variable) -> dict[str, str]:
    return {"start": repr(var.start)} if var.start is not None else {}


def _output_vrs(plant: Plant) -> list[int]:
    return [vr for vr, var in enumerate(plant.variables) if var.kind == "state"]


def model_description_fmi2(plant: Plant, token: str, sources: list[str]) -> str:
    """modelDescription.xml for FMI 2.0 co-simulation."""
    root = _root(plant, 2, token)
    cs = ET.SubElement(root, "CoSimulation", {"modelIdentifier": plant.name, **_CS_FMI2})
    files = ET.SubElement(cs, "SourceFiles")
    for name in sources:
        ET.SubElement(files, "File", name=name)
    _common_sections(root, plant)
    variables = ET.SubElement(root, "ModelVariables")
    for vr, var in enumerate(plant.variables):
        sv = ET.SubElement(variables, "ScalarVariable", _variable_attrs(vr, var))
        ET.SubElement(sv, "Real", {**_start(var), "unit": var.unit})
    structure = ET.SubElement(root, "ModelStructure")
    outputs = ET.SubElement(structure, "Outputs")
    initial = ET.SubElement(structure, "InitialUnknowns")
    for vr in _output_vrs(plant):  # index = position in ModelVariables = vr + 1
        ET.SubElement(outputs, "Unknown", index=str(vr + 1), dependencies="")
        ET.SubElement(initial, "Unknown", index=str(vr + 1))
    return _xml_text(root)


def model_description_fmi3(plant: Plant, token: str) -> str:
    """modelDescription.xml for FMI 3.0 co-simulation."""
    root = _root(plant, 3, token)
    ET.SubElement(root, "CoSimulation", {"modelIdentifier": plant.name, **_CS_FMI3})
    _common_sections(root, plant)
    variables = ET.SubElement(root, "ModelVariables")
    for vr, var in enumerate(plant.variables):
        attrs = _variable_attrs(vr, var) | _start(var) | {"unit": var.unit}
        ET.SubElement(variables, "Float64", attrs)
    structure = ET.SubElement(root, "ModelStructure")
    for vr in _output_vrs(plant):
        ET.SubElement(structure, "Output", valueReference=str(vr), dependencies="")
    for vr in _output_vrs(plant):
        ET.SubElement(structure, "InitialUnknown", valueReference=str(vr))
    return _xml_text(root)


def build_description_fmi3(plant: Plant, c_sources: list[str]) -> str:
    """sources/buildDescription.xml for FMI 3.0."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(root, "BuildConfiguration", modelIdentifier=plant.name)
    fileset = ET.SubElement(config, "SourceFileSet", language="C99")
    for name in c_sources:
        ET.SubElement(fileset, "SourceFile", name=name)
    ET.SubElement(config, "Library", name="m")
    return _xml_text(root)


# ---------------------------------------------------------------- hashing and compiling


def _input_files(folder: Path, version: int) -> list[Path]:
    shell = [SHELL_DIR / f for f in (*SHELL_SOURCES, *SHELL_HEADERS, f"fmi{version}_shell.c")]
    plant = sorted(p for p in folder.iterdir() if p.suffix in (".c", ".h", ".toml"))
    headers = [FMI_HEADER_DIR / h for h in FMI_HEADERS[version]]
    return [*shell, *plant, *headers, Path(__file__).resolve()]


def input_hash(folder: Path, version: int) -> str:
    """SHA-256 over every build input: sources, headers, tomls, build.py, compiler, flags."""
    digest = hashlib.sha256(f"fmi{version}|{CC}|{CFLAGS}|{LIBS}".encode())
    for path in _input_files(folder, version):
        try:
            digest.update(f"\0{path.name}\0".encode() + path.read_bytes())
        except OSError as exc:
            raise FmuBuildError(f"{path}: cannot read build input: {exc}") from exc
    return digest.hexdigest()


def _plant_hash(folder: Path) -> str:
    """Hash of the model content only (the same for FMI 2.0 and 3.0): the token source."""
    digest = hashlib.sha256()
    for path in sorted(folder.glob("*.toml")) + sorted(folder.glob("*.[ch]")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def _stage_sources(plant: Plant, version: int, token: str, sources: Path) -> list[str]:
    """Copy and generate all C sources into ``sources``; return the C file names."""
    sources.mkdir(parents=True)
    shell = (*SHELL_SOURCES, *SHELL_HEADERS, f"fmi{version}_shell.c")
    copies = [SHELL_DIR / f for f in shell] + [FMI_HEADER_DIR / h for h in FMI_HEADERS[version]]
    copies += sorted(plant.folder.glob("*.[ch]"))
    for path in copies:
        shutil.copy2(path, sources / path.name)
    (sources / "config.h").write_text(config_header(plant, token))
    return sorted(p.name for p in sources.glob("*.c"))


def compile_binary(sources: Path, c_files: list[str], output: Path) -> None:
    """Compile ``c_files`` in ``sources`` into the shared library ``output``."""
    output.parent.mkdir(parents=True, exist_ok=True)
    cmd = [
        CC,
        *CFLAGS,
        "-I",
        str(sources),
        *[str(sources / f) for f in c_files],
        "-o",
        str(output),
        *LIBS,
    ]
    try:
        result = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except OSError as exc:
        raise FmuBuildError(f"{output.name}: cannot run {CC}: {exc}") from exc
    if result.returncode != 0:
        raise FmuBuildError(f"{sources}: {CC} failed ({' '.join(cmd)}):\n{result.stderr}")


def _zip_dir(folder: Path, archive: Path) -> None:
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in sorted(folder.rglob("*")):
            if path.is_file():
                zf.write(path, path.relative_to(folder).as_posix())


def _assemble(plant: Plant, version: int, token: str, stage: Path) -> Path:
    """Stage, compile and zip one FMU inside ``stage``; return the archive path."""
    content = stage / "fmu"
    c_files = _stage_sources(plant, version, token, content / "sources")
    binary = content / "binaries" / PLATFORM[version] / f"{plant.name}.so"
    compile_binary(content / "sources", c_files, binary)
    if version == 2:
        all_sources = sorted(p.name for p in (content / "sources").iterdir())
        xml = model_description_fmi2(plant, token, [f for f in all_sources if f.endswith(".c")])
    else:
        (content / "sources" / "buildDescription.xml").write_text(
            build_description_fmi3(plant, c_files)
        )
        xml = model_description_fmi3(plant, token)
    (content / "modelDescription.xml").write_text(xml)
    archive = stage / f"{plant.name}.fmu"
    _zip_dir(content, archive)
    return archive


# ---------------------------------------------------------------- public API


@contextlib.contextmanager
def _locked(lock_path: Path) -> Iterator[None]:
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "w") as handle:
        fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def fmu_path(name: str, fmi_version: int = 2, build_dir: Path = BUILD_DIR) -> Path:
    """Where the FMU of plant ``name`` for ``fmi_version`` is (or will be) built."""
    return build_dir / f"fmi{fmi_version}" / f"{name}.fmu"


def _hash_path(fmu: Path) -> Path:
    return fmu.with_name(fmu.name + ".sha256")


def _up_to_date(fmu: Path, digest: str) -> bool:
    hash_file = _hash_path(fmu)
    return fmu.is_file() and hash_file.is_file() and hash_file.read_text().strip() == digest


def _build(folder: Path, version: int, fmu: Path, digest: str) -> None:
    plant = load_plant(folder)
    token = instantiation_token(_plant_hash(folder))
    with tempfile.TemporaryDirectory(dir=fmu.parent, prefix=f".{plant.name}-") as tmp:
        archive = _assemble(plant, version, token, Path(tmp))
        os.replace(archive, fmu)
        hash_tmp = Path(tmp) / "hash"
        hash_tmp.write_text(digest + "\n")
        os.replace(hash_tmp, _hash_path(fmu))


def build_fmu(
    name: str,
    fmi_version: int = 2,
    force: bool = False,
    *,
    plants_dir: Path = FMUS_DIR,
    build_dir: Path = BUILD_DIR,
) -> tuple[Path, bool]:
    """Build if missing or out of date; return (FMU path, whether it was built)."""
    if fmi_version not in PLATFORM:
        raise FmuBuildError(f"unsupported FMI version {fmi_version} (use 2 or 3)")
    folder = plant_dir(name, plants_dir)
    fmu = fmu_path(name, fmi_version, build_dir)
    fmu.parent.mkdir(parents=True, exist_ok=True)
    with _locked(fmu.parent / f".{name}.lock"):
        digest = input_hash(folder, fmi_version)
        if not force and _up_to_date(fmu, digest):
            return fmu, False
        _build(folder, fmi_version, fmu, digest)
    return fmu, True


def ensure_fmu(
    name: str,
    fmi_version: int = 2,
    force: bool = False,
    *,
    plants_dir: Path = FMUS_DIR,
    build_dir: Path = BUILD_DIR,
) -> Path:
    """Return the path of the built FMU of plant ``name``, (re)building it if needed.

    Raises FmuBuildError (naming the file and, for compile errors, gcc's stderr).
    """
    return build_fmu(name, fmi_version, force, plants_dir=plants_dir, build_dir=build_dir)[0]


def main(argv: list[str] | None = None) -> int:
    """Command line entry point: build the named plants (default all)."""
    summary = (__doc__ or "").split("\n")[0]
    parser = argparse.ArgumentParser(prog="python -m fmus.build", description=summary)
    parser.add_argument("names", nargs="*", metavar="NAME", help="plants (default: all)")
    parser.add_argument("--fmi", nargs="+", type=int, choices=(2, 3), default=[2, 3])
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    args = parser.parse_args(argv)
    try:
        for name in args.names or builtin_plants():
            for version in args.fmi:
                path, built = build_fmu(name, version, args.force)
                print(f"{'built' if built else 'up to date'}: {path}")
    except FmuBuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
