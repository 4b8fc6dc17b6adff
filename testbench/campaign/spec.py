"""Campaign files: a base scenario, matrix axes over any scenario key, extra cases, repeats and
criteria, expanded into one validated scenario per case before anything runs.

Why expand to scenario *text*: each case's `runs/<case-id>/scenario.toml` is then an ordinary
scenario that `hilbench run` reproduces on its own, and `load_scenario` validates every case
with the same rules as a hand-written file. Every problem of the campaign file and of every
case is collected and raised as one `ConfigError` (exit code 2, nothing written).

```toml
name = "loss-delay"
base = "../scenarios/hovercraft_case1.toml"   # relative to this file
repeats = 1                                  # > 1: ids get _r1.._rN, seeds base seed + r - 1

[set]                                        # applied to every case (dotted keys or tables)
duration = 30.0

[matrix]                                     # the cartesian product of the axes, in file order
"plant.parameters.uncertainty" = [0.0, 0.1]  # short form: the axis is named after the last part
[matrix.loss]                                # long form: several keys set together, labels
keys = ["link.impair.to_controller.loss", "link.impair.to_plant.loss"]
values = [0.0, 0.1]

[criteria]                                   # merged into every case's scenario criteria
max_rmse_pos_m = 0.5

[[cases]]                                    # explicit extra cases
id = "outage"                                # default: the base file's stem (+ its set values)
base = "../scenarios/faults/hovercraft_outage_failsafe.toml"
set = { duration = 20.0 }
criteria = { max_rmse_pos_m = 0.6 }
```
"""

from __future__ import annotations

import copy
import hashlib
import math
import tempfile
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import tomli_w

from hil.errors import ConfigError, Problem
from hil.toml_file import path_problem, read_toml
from testbench.campaign.keys import (  # noqa: F401 - re-exported: the campaign's key helpers
    ANY,
    LIST,
    SCENARIO_SCHEMA,
    absolute_paths,
    check_key,
    flatten,
    get_key,
    set_key,
    split_key,
)
from testbench.campaign.matrix import Axis, matrix_axes, matrix_drafts, sanitise, value_label
from testbench.scenario.problems import Problems
from testbench.scenario.schema import load_scenario

MAX_REPEATS = 1000
MAX_CASES = 10_000  # runs of one campaign (matrix product and explicit cases, x repeats)
TOP_KEYS = {"name", "description", "base", "repeats", "set", "matrix", "criteria", "cases"}
CASE_KEYS = {"id", "base", "set", "criteria"}


@dataclass(frozen=True)
class Case:
    """One run of the campaign: its scenario text is complete and validated."""

    id: str
    base: Path
    text: str
    seed: int
    clock: str
    duration: float
    hash: str
    axes: dict[str, str | None] = field(default_factory=dict)  # axis name -> label
    axis_values: dict[str, Any] = field(default_factory=dict)  # axis name -> raw value
    repeat: int = 1
    explicit: bool = False


@dataclass(frozen=True)
class Campaign:
    path: Path
    name: str
    description: str
    axes: tuple[Axis, ...]
    cases: tuple[Case, ...]
    repeats: int = 1


def hilbench_version() -> str:
    try:
        return metadata.version("hilbench")
    except metadata.PackageNotFoundError:
        return "unknown"


def content_hash(text: str, seed: int) -> str:
    """What --resume compares: the case's scenario text, its seed and the hilbench version."""
    h = hashlib.sha256()
    for part in (text, str(seed), hilbench_version()):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


# --- loading --------------------------------------------------------------------------------


class _Reader(Problems):
    """The shared collector plus the campaign's path and the base scenarios it read."""

    def __init__(self, path: Path) -> None:
        super().__init__(str(path))
        self.path = path
        self.bases: dict[Path, dict] = {}

    def base(self, key: str, value: Any) -> tuple[Path, dict] | None:
        why = path_problem(value)
        if why is not None:
            self.bad(key, value[:200] if isinstance(value, str) else value,
                     f"the path of a scenario file (relative to the campaign): {why}")
            return None
        try:
            path = (self.path.parent / value).resolve()
        except OSError as exc:
            self.bad(key, value, f"the path of a scenario file ({exc.strerror})")
            return None
        if path not in self.bases:
            try:
                self.bases[path] = read_toml(path, "scenario file")[1]
            except ConfigError as exc:
                p = exc.problems[0]
                if p.key == "(file)" and p.expected == "an existing scenario file":
                    self.bad(key, value, f"an existing scenario file (looked for {path})")
                else:
                    self.problems.append(p)
                return None
        return path, self.bases[path]

    def check(self, base: tuple[Path, dict], where: str, key: str, value: Any) -> bool:
        """Is `key` a key of the base scenario (or a known scenario key)? Else a problem."""
        expected = check_key(base[1], key) if key else "a non-empty dotted key"
        if expected:
            self.bad(where, key, f"{expected} (base scenario {base[0]})")
        return not expected


def load_campaign(path: str | Path) -> Campaign:
    """Parse, expand and validate; raises one ConfigError holding every problem."""
    path = Path(path)
    r = _Reader(path)
    doc = read_toml(path, "campaign file")[1]
    r.unknown(doc, TOP_KEYS, what="campaign keys")
    name, repeats = _name_and_repeats(r, doc, path)
    base = r.base("base", doc["base"]) if "base" in doc else None
    common = flatten(r.table(doc, "set", required=False))
    criteria = r.table(doc, "criteria", required=False)
    axes, declared = matrix_axes(r, doc, base)
    raw = _case_tables(r, doc)
    if not declared and not raw:
        r.bad("matrix", doc.get("matrix"), "at least one axis with values, or a [[cases]] entry")
    if axes and base is None:
        r.bad("base", None, "the base scenario the matrix varies")
    drafts: list[tuple[str, Path, dict, dict[str, Any], bool]] = []
    n_matrix = math.prod(len(a.values) for a in axes) if axes else 0
    if (n_matrix + len(raw)) * repeats > MAX_CASES:
        r.bad("matrix", f"{n_matrix + len(raw)} cases x {repeats} repeats",
              f"at most {MAX_CASES} runs in one campaign")
        raise ConfigError(r.problems)
    if base is not None and axes:
        for key, value in common.items():
            r.check(base, f"set.{key}", key, value)
        drafts += matrix_drafts(base, axes, common, criteria)
    for i, c in enumerate(raw):
        draft = _explicit(r, i, c, base, common, criteria)
        if draft is not None:
            drafts.append(draft)
    cases = _validate(r, _expand(r, drafts, repeats, axes))
    return Campaign(path=path.resolve(), name=name, description=str(doc.get("description", "")),
                    axes=tuple(axes), cases=tuple(cases), repeats=repeats)


def _name_and_repeats(r: _Reader, doc: dict, path: Path) -> tuple[str, int]:
    """The campaign's name (default: the file's stem) and its repeats (default 1)."""
    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not name:
        r.bad("name", name, "a non-empty string")
        name = path.stem
    repeats = doc.get("repeats", 1)
    if (not isinstance(repeats, int) or isinstance(repeats, bool)
            or not 1 <= repeats <= MAX_REPEATS):
        r.bad("repeats", repeats, f"an integer in [1, {MAX_REPEATS}]")
        repeats = 1
    return sanitise(name, "campaign"), repeats


def _case_tables(r: _Reader, doc: dict) -> list[dict]:
    """The [[cases]] tables (none if the key is not an array of tables)."""
    raw = doc.get("cases", [])
    if not isinstance(raw, list) or not all(isinstance(c, dict) for c in raw):
        r.bad("cases", raw, "an array of tables ([[cases]])")
        raw = []
    return raw


def _explicit(r: _Reader, i: int, c: dict, base: tuple[Path, dict] | None,
              common: dict[str, Any], criteria: dict) -> tuple | None:
    where = f"cases[{i}]"
    r.unknown(c, CASE_KEYS, where, what="case keys")
    own = r.base(f"{where}.base", c["base"]) if "base" in c else base
    if own is None:
        if "base" not in c:
            r.bad(f"{where}.base", None, "a base scenario (here or at the top of the file)")
        return None
    values = flatten(c.get("set", {})) if isinstance(c.get("set", {}), dict) else None
    if values is None:
        r.bad(f"{where}.set", c.get("set"), "a table of scenario keys")
        values = {}
    crit = c.get("criteria", {})
    if not isinstance(crit, dict):
        r.bad(f"{where}.criteria", crit, "a table of criteria")
        crit = {}
    merged = {**common, **values}
    for key, value in merged.items():
        r.check(own, f"{where}.set.{key}" if key in values else f"set.{key}", key, value)
    cid = c.get("id")
    if cid is None:
        cid = "_".join([own[0].stem] + [f"{k.rsplit('.', 1)[-1]}={value_label(v)}"
                                        for k, v in values.items()])
    elif not isinstance(cid, str) or not cid:
        r.bad(f"{where}.id", cid, "a non-empty string")
        return None
    return sanitise(cid), own[0], merged, {**criteria, **crit}, True


def _expand(r: _Reader, drafts: list[tuple], repeats: int, axes: list[Axis]) -> list[dict]:
    """Drafts -> one document per case and repeat, with duplicate ids reported."""
    out: list[dict] = []
    seen: dict[str, int] = {}
    for n, (cid, base_path, values, criteria, explicit) in enumerate(drafts):
        doc = copy.deepcopy(r.bases[base_path])
        absolute_paths(doc, base_path.parent)
        try:
            for key, value in values.items():
                set_key(doc, key, value)
        except KeyError as exc:
            r.bad("matrix" if not explicit else "cases", exc.args[0],
                  "a scenario key that can be set (an index into an existing array)")
            continue
        absolute_paths(doc, r.path.parent, only=set(values))
        if criteria:
            doc["criteria"] = {**(doc.get("criteria") or {}), **criteria}
        base_seed = doc.get("seed", 0) if isinstance(doc.get("seed", 0), int) else 0
        for rep in range(1, repeats + 1):
            case_id = f"{cid}_r{rep}" if repeats > 1 else cid
            low = case_id.lower()
            if low in seen:
                r.bad("cases" if explicit else "matrix", case_id,
                      f"distinct case ids: case {n + 1} has the same id as case "
                      f"{seen[low] + 1} (give the case an id)")
                continue
            seen[low] = n
            d = copy.deepcopy(doc)
            d["name"] = case_id
            if repeats > 1:
                d["seed"] = base_seed + rep - 1
            axis_values, labels = {}, {}
            for a in axes:
                found, v = get_key(d, a.keys[0])
                axis_values[a.name] = v if found else None
                labels[a.name] = a.label_of(v) if found else None
            out.append({"id": case_id, "base": base_path, "doc": d, "repeat": rep,
                        "explicit": explicit, "axis_values": axis_values, "labels": labels})
    return out


def case_text(doc: dict, case_id: str, campaign: Path, base: Path) -> str:
    head = (f"# Case {case_id} of the campaign {campaign.name} (base scenario {base.name}),\n"
            "# written by `hilbench campaign`; it runs on its own with `hilbench run`.\n")
    return head + tomli_w.dumps(doc)


def _validate(r: _Reader, drafts: list[dict]) -> list[Case]:
    """Every case through `load_scenario` (and its plant parameters through the FMU), so
    all problems of all cases are reported before the first run."""
    problems: list[Problem] = []
    cases: list[Case] = []
    with tempfile.TemporaryDirectory(prefix="hilbench-campaign-") as tmp:
        for d in drafts:
            text = case_text(d["doc"], d["id"], r.path, d["base"])
            file = Path(tmp) / f"{d['id']}.toml"
            file.write_text(text)
            where = f"{r.file} (case {d['id']}, base {d['base']})"
            try:
                s = load_scenario(file)
                problems += [Problem(where, p.key, p.value, p.expected)
                             for p in _parameter_problems(s)]
            except ConfigError as exc:
                problems += [Problem(where if p.file == str(file) else p.file, p.key, p.value,
                                     p.expected) for p in exc.problems]
                continue
            cases.append(Case(
                id=d["id"], base=d["base"], text=text, seed=s.seed, clock=s.clock,
                duration=s.duration, hash=content_hash(text, s.seed),
                axes=d["labels"], axis_values=d["axis_values"],
                repeat=d["repeat"], explicit=d["explicit"]))
    if problems or r.problems:
        raise ConfigError(r.problems + _dedupe(problems))
    return cases


def _dedupe(problems: list[Problem]) -> list[Problem]:
    """The same problem in many cases (a misspelt parameter of the base) is one line that
    names the cases."""
    groups: dict[tuple, list[Problem]] = {}
    for p in problems:
        groups.setdefault((p.key, p.expected), []).append(p)
    out = []
    for same in groups.values():
        files = list(dict.fromkeys(p.file for p in same))
        if len(files) == 1:
            out.append(same[0])
            continue
        ids = [f.split("(case ", 1)[-1].split(",", 1)[0] for f in files]
        shown = ", ".join(ids[:3]) + (f" and {len(ids) - 3} more" if len(ids) > 3 else "")
        head = files[0].split(" (case ", 1)[0]
        values = list({repr(p.value): p.value for p in same}.values())
        out.append(Problem(f"{head} (cases {shown})", same[0].key,
                           values[0] if len(values) == 1 else values, same[0].expected))
    return out


_MD_CACHE: dict[tuple[str, int | None], Any] = {}


def _parameter_problems(s) -> list[Problem]:
    """Plant parameters against the binding and the FMU (built-in FMUs are built here, once,
    so parallel runs never race to build them)."""
    from fmpy import read_model_description

    from testbench.running.plant_setup import resolve_fmu, resolve_parameter

    if s.binding is None:
        return []
    key = (str(s.plant.binding), s.plant.fmi_version)
    if key not in _MD_CACHE:
        _MD_CACHE[key] = read_model_description(str(resolve_fmu(s.binding,
                                                                s.plant.fmi_version)))
    md = _MD_CACHE[key]
    out = []
    for name, value in s.plant.parameters.items():
        var, expected = resolve_parameter(name, s.binding, md)
        if var is None:
            out.append(Problem(str(s.path), f"plant.parameters.{name}", value, expected))
    return out
