"""Configs cannot crash it: the shipped scenarios, bindings and campaigns, mutated (odd types,
huge, negative and non-finite numbers, strings with braces, NUL or 100,000 characters, device
paths, escaping names; keys deleted and added), either load or raise one ConfigError; never
another exception, never a hang. The CLI on a few such files exits 2 without a traceback.

Derandomized (the same cases on every run), so a failure reproduces; each property has a
fixed number of examples, a per-example deadline wide enough for a loaded machine (a hang
still fails it) and a CPU-time budget."""

from __future__ import annotations

import copy
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.binding import load_binding
from hil.errors import ConfigError
from testbench.campaign.spec import absolute_paths, load_campaign
from testbench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = sorted((ROOT / "scenarios").rglob("*.toml"))
BINDINGS = sorted((ROOT / "fmus").glob("*/binding.toml"))
CAMPAIGNS = sorted((ROOT / "campaigns").glob("*.toml"))

ODD_STRINGS = [
    "", "}", "{", "{}", "{0}", "{python.__class__.__mro__}", "{binding[0]}", "{python!r}",
    "{python:>99999}", "a\0b", "\0", "/dev/zero", "/dev/null", "/proc/self/mem", "/", ".",
    "..", "../../x", "/tmp/x", "x" * 100_000, "a/" * 3000, "é" * 300, "nan", "inf", "-1",
    "auto", "udp:127.0.0.1:0", "udp:999.0.0.1:99999", "can:virtual:x", "can:udp_multicast:",
    "telemetry", "lockstep", "realtime", "cvode", "me", "can", "mavlink", "\n\t", "💥",
]
ODD_NUMBERS = [0, -1, 1, 2, 3, -(2**63), 2**63 - 1, 2**64, 10**30, 1e18, 1e308, -1e308,
               float("nan"), float("inf"), float("-inf"), 1e-320, -0.0, 0.5, 1e-9, True, False]


def _leaf() -> st.SearchStrategy:
    return st.one_of(
        st.sampled_from(ODD_STRINGS), st.sampled_from(ODD_NUMBERS),
        st.integers(), st.floats(allow_nan=True, allow_infinity=True),
        st.text(alphabet=st.sampled_from("{}[]:.!/\\\0ab_0"), max_size=12),
    )


ODD_VALUES = st.recursive(
    _leaf(), lambda inner: st.one_of(st.lists(inner, max_size=4),
                                     st.dictionaries(st.sampled_from(["a", "name", "0", "x.y",
                                                                      "{}", "file"]),
                                                     inner, max_size=3)),
    max_leaves=6)


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path of a document (into tables and arrays)."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*prefix, i))
    return out


def _parent(doc: Any, path: tuple) -> Any:
    for part in path[:-1]:
        doc = doc[part]
    return doc


@st.composite
def mutated(draw, doc: dict) -> dict:
    """`doc` with one to three mutations: replace a value, delete a key, add a key."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        op = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if not paths:
            op = "add"
        if op == "add":
            tables = [()] + [p for p in paths if isinstance(_parent(doc, (*p, 0)), dict)]
            where = draw(st.sampled_from(tables))
            table = _parent(doc, (*where, 0))
            key = draw(st.sampled_from(["extra", "name", "duration", "seed", "binding",
                                        "command", "source", "file", "dbc", "base", "repeats",
                                        "x" * 300, "a\0b", "}"]))
            table[key] = draw(ODD_VALUES)
            continue
        path = draw(st.sampled_from(paths))
        parent = _parent(doc, path)
        if op == "delete":
            del parent[path[-1]]
        else:
            parent[path[-1]] = draw(ODD_VALUES)
    return doc


def _write(tmp: Path, doc: dict) -> Path | None:
    try:
        text = tomli_w.dumps(doc)
    except (TypeError, ValueError):  # not representable as TOML (e.g. an array of tables in
        return None                  # a mixed array): nothing a user could write either
    tmp.mkdir(parents=True, exist_ok=True)
    f = tmp / "fuzzed.toml"
    f.write_text(text)
    return f


def _scenario_doc(path: Path) -> dict:
    import tomllib
    doc = tomllib.loads(path.read_text())
    absolute_paths(doc, path.parent)
    return doc


def _binding_doc(path: Path) -> dict:
    import tomllib
    doc = tomllib.loads(path.read_text())
    can = doc.get("can")
    if isinstance(can, dict) and isinstance(can.get("dbc"), str):
        can["dbc"] = str((path.parent / can["dbc"]).resolve())
    return doc


def _campaign_doc(path: Path) -> dict:
    import tomllib
    doc = tomllib.loads(path.read_text())
    for table in [doc, *doc.get("cases", [])]:
        if isinstance(table.get("base"), str):
            table["base"] = str((path.parent / table["base"]).resolve())
    return doc


def _loads_or_config_error(load, file: Path | None) -> None:
    if file is None:
        return
    try:
        load(file)
    except ConfigError as exc:
        assert exc.problems, "a ConfigError names at least one problem"
        for p in exc.problems:
            assert len(str(p)) < 20_000, "a problem is one readable line, not the whole input"


KINDS = {
    "scenario": (SCENARIOS, _scenario_doc, load_scenario),
    "binding": (BINDINGS, _binding_doc, load_binding),
    "campaign": (CAMPAIGNS, _campaign_doc, load_campaign),
}
EXAMPLES = {"scenario": 2000, "binding": 1200, "campaign": 300}


def _property(kind: str):
    files, read, load = KINDS[kind]
    docs = [read(f) for f in files]

    @settings(max_examples=EXAMPLES[kind], deadline=60_000, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.function_scoped_fixture])
    @given(data=st.data())
    def check(tmp_path: Path, data) -> None:
        doc = data.draw(st.sampled_from(docs).flatmap(mutated))
        _loads_or_config_error(load, _write(tmp_path / kind, doc))

    return check


@pytest.mark.parametrize("kind", list(KINDS))
def test_mutated_configs_load_or_raise_config_error(kind: str, tmp_path: Path) -> None:
    assert KINDS[kind][0], f"no shipped {kind} files found"
    t0 = time.process_time()  # CPU, not wall: a loaded CI machine must not fail it
    _property(kind)(tmp_path)
    assert time.process_time() - t0 < 120, "the property takes CI-sized CPU time"


def test_shipped_configs_load() -> None:
    """The seeds of the mutations are good files."""
    for f in SCENARIOS:
        load_scenario(f)
    for f in BINDINGS:
        load_binding(f)
    for f in CAMPAIGNS:
        load_campaign(f)


def test_devices_and_fifos_are_refused_at_once(tmp_path: Path) -> None:
    """/dev/zero as any file, a FIFO without a writer: one ConfigError, no hang."""
    import os
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    for bad in (Path("/dev/zero"), fifo, tmp_path, tmp_path / ("x" * 300),
                Path("a\0b.toml"), Path("y" * 100_000)):
        for load in (load_scenario, load_binding, load_campaign):
            t0 = time.perf_counter()
            with pytest.raises(ConfigError):
                load(bad)
            assert time.perf_counter() - t0 < 1.0


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(Path(sys.executable).parent / "hilbench"), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=60)


def test_cli_on_bad_files_exits_2_without_a_traceback(tmp_path: Path) -> None:
    scenario = _scenario_doc(ROOT / "scenarios" / "hovercraft_case1.toml")
    bad = {
        "dev_zero_binding": {**scenario, "plant": {**scenario["plant"],
                                                    "binding": "/dev/zero"}},
        "long_duration": {**scenario, "duration": 1e18},
        "mro": {**scenario, "controller": {**scenario["controller"],
                                           "command": ["{python.__class__.__mro__}"]}},
        "brace": {**scenario, "controller": {**scenario["controller"],
                                             "command": ["python", "}"]}},
        "nul": {**scenario, "controller": {**scenario["controller"], "command": ["py\0"]}},
        "long_path": {**scenario, "plant": {**scenario["plant"], "binding": "b" * 100_000}},
        "reference": {**scenario, "reference": {"source": "nowhere"}},
    }
    for name, doc in bad.items():
        f = tmp_path / f"{name}.toml"
        f.write_text(tomli_w.dumps(doc))
        out = _cli("run", str(f), "--out", str(tmp_path / "runs" / name), cwd=tmp_path)
        assert out.returncode == 2, (name, out.stdout, out.stderr)
        assert "Traceback" not in out.stderr + out.stdout, name
        assert len(out.stderr.strip().splitlines()) >= 1
    out = _cli("run", "/dev/zero", cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    campaign = tmp_path / "c.toml"
    campaign.write_text(tomli_w.dumps({"base": "/dev/zero", "matrix": {"seed": [1, 2]}}))
    out = _cli("campaign", str(campaign), "--out", str(tmp_path / "cruns"), cwd=tmp_path)
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr


@pytest.mark.parametrize("signals", ["", [], {"actuators": ""}, {"actuators": {"T1": 3}}])
def test_a_can_binding_whose_signals_are_not_tables_is_a_config_error(tmp_path, signals):
    """Found by the fuzz above once new bindings changed its draws: the CAN session keys
    read `signals.actuators.*.applied` before the shape of `signals` was known."""
    import tomllib

    root = Path(__file__).resolve().parents[2]
    doc = tomllib.loads((root / "fmus" / "rov" / "binding.toml").read_text())
    doc["can"]["dbc"] = str(root / "fmus" / "rov" / doc["can"]["dbc"])
    doc["fmu"] = "rov"
    doc["signals"] = signals
    path = tmp_path / "binding.toml"
    path.write_text(tomli_w.dumps(doc))
    with pytest.raises(ConfigError):
        load_binding(path)
