"""The limits a config cannot cross (issue 16, point 5) and controller command paths resolved
against the scenario's folder (point 7)."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
import tomli_w

from hil.binding import load_binding
from hil.errors import ConfigError, ControllerError
from testbench.campaign.spec import absolute_paths, load_campaign
from testbench.running.controller_process import expand_command
from testbench.scenario.names import sanitise
from testbench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
CASE1 = ROOT / "scenarios" / "hovercraft_case1.toml"


def _doc() -> dict:
    doc = tomllib.loads(CASE1.read_text())
    absolute_paths(doc, CASE1.parent)
    return doc


def _write(folder: Path, doc: dict, name: str = "s.toml") -> Path:
    f = folder / name
    f.write_text(tomli_w.dumps(doc))
    return f


def _problems(load, path: Path) -> str:
    with pytest.raises(ConfigError) as exc:
        load(path)
    return str(exc.value)


@pytest.mark.parametrize("name, safe", [("../../x", "x"), ("/tmp/x", "tmp-x"), ("..", "scenario"),
                                        ("a b/c", "a-b-c"), ("case1", "case1")])
def test_scenario_name_is_one_safe_folder_name(tmp_path, name, safe):
    doc = _doc()
    doc["name"] = name
    s = load_scenario(_write(tmp_path, doc))
    assert s.name == safe
    assert Path("runs", s.name).resolve().parent == Path("runs").resolve()


def test_campaign_name_is_sanitised(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text(tomli_w.dumps({"name": "../../evil", "base": str(CASE1),
                                "set": {"duration": 1.0}, "matrix": {"seed": [1, 2]}}))
    c = load_campaign(f)
    assert c.name == "evil"
    assert all("/" not in case.id for case in c.cases)


@pytest.mark.parametrize("key, value, expected", [
    ("duration", 1e18, "a positive number up to 604800"),
    ("seed", -1, "a non-negative integer"),
])
def test_top_level_bounds(tmp_path, key, value, expected):
    doc = _doc()
    doc[key] = value
    assert expected in _problems(load_scenario, _write(tmp_path, doc))


def test_plant_steps_are_bounded(tmp_path):
    doc = _doc()
    doc["duration"] = 600_000.0
    doc["plant"]["step"] = 1e-4
    doc["controller"]["period"] = 0.1
    assert "plant steps" in _problems(load_scenario, _write(tmp_path, doc))


@pytest.mark.parametrize("word, expected", [
    ("{python.__class__.__mro__}", "placeholders by name only"),
    ("{binding[0]}", "placeholders by name only"),
    ("{python!r}", "placeholders by name only"),
    ("{nope}", "placeholders by name only"),
    ("}", "balanced placeholders"),
    ("a\0b", "without NUL"),
    ("x" * 10_000, "at most 8192 characters"),
])
def test_bad_command_words_are_problems(tmp_path, word, expected):
    doc = _doc()
    doc["controller"]["command"] = ["{python}", word]
    text = _problems(load_scenario, _write(tmp_path, doc))
    assert "controller.command[1]" in text and expected in text
    assert len(text) < 2000


def test_expand_command_by_name_only():
    assert expand_command(("{python}", "--b={binding}", "{{lit}}"), {"binding": "B"})[1:] == \
        ["--b=B", "{lit}"]
    with pytest.raises(ControllerError):
        expand_command(("{python.__class__}",), {})
    with pytest.raises(ControllerError):
        expand_command(("{link}",), {})  # a known name without a value


def test_command_paths_resolve_against_the_scenario_folder(tmp_path):
    (tmp_path / "ctl").mkdir()
    (tmp_path / "ctl" / "run.sh").write_text("#!/bin/sh\n")
    (tmp_path / "my_controller.py").write_text("")
    doc = _doc()
    doc["controller"]["command"] = ["{python}", "./my_controller.py", "ctl/run.sh", "-m",
                                    "my_controller.py", "--gain", "2", "missing.py",
                                    "{binding}"]
    s = load_scenario(_write(tmp_path, doc))
    assert s.controller.command == (
        "{python}", str(tmp_path / "my_controller.py"), str(tmp_path / "ctl" / "run.sh"),
        "-m", "my_controller.py", "--gain", "2", "missing.py", "{binding}")


def test_module_commands_stay_as_they_are():
    s = load_scenario(CASE1)
    assert s.controller.command == tuple(_doc()["controller"]["command"])
    assert s.controller.command[1] == "-m"


@pytest.mark.parametrize("reference, expected", [
    ({"source": "nowhere"}, "reference.source"),
    ({"source": 3}, "reference.source"),
    ({"name": "case1", "k": [1, 2]}, "reference.k"),
    ({"name": "case1", "a b": 1.0}, "a parameter name"),
])
def test_reference_is_validated(tmp_path, reference, expected):
    doc = _doc()
    doc["reference"] = reference
    assert expected in _problems(load_scenario, _write(tmp_path, doc))


def test_telemetry_reference_loads(tmp_path):
    doc = _doc()
    doc["reference"] = {"source": "telemetry"}
    assert load_scenario(_write(tmp_path, doc)).reference == {"source": "telemetry"}


@pytest.mark.parametrize("binding", ["/dev/zero", "b" * 100_000, "a\0b", "x/" * 3000])
def test_bad_binding_paths_are_problems(tmp_path, binding):
    doc = _doc()
    doc["plant"]["binding"] = binding
    text = _problems(load_scenario, _write(tmp_path, doc))
    assert "plant.binding" in text or "/dev/zero" in text
    assert len(text) < 2000


@pytest.mark.parametrize("scale", ["nan", "inf", "-inf", "1e300"])
def test_binding_scale_finite(tmp_path, scale):
    text = (ROOT / "fmus" / "hovercraft" / "binding.toml").read_text()
    f = tmp_path / "binding.toml"
    f.write_text(text.replace("scale = 1.5", f"scale = {scale}"))
    assert "signals.actuators.tau_u.scale" in _problems(load_binding, f)


def test_binding_limits_finite(tmp_path):
    text = (ROOT / "fmus" / "hovercraft" / "binding.toml").read_text()
    f = tmp_path / "binding.toml"
    f.write_text(text.replace("limits = [-1.5, 1.5]", "limits = [nan, 1.5]"))
    assert "signals.actuators.tau_u.limits" in _problems(load_binding, f)


def test_huge_file_is_refused(tmp_path):
    f = tmp_path / "big.toml"
    with open(f, "wb") as out:
        out.truncate(17 * 1024 * 1024)
    assert "at most 16777216 bytes" in _problems(load_scenario, f)


def test_jitter_trace_device_is_refused(tmp_path):
    doc = _doc()
    doc.setdefault("link", {})["impair"] = {"to_plant": {"jitter": {"dist": "trace",
                                                                      "file": "/dev/zero"}}}
    assert "jitter.file" in _problems(load_scenario, _write(tmp_path, doc))


def test_campaign_case_count_is_bounded(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text(tomli_w.dumps({"base": str(CASE1), "repeats": 1000,
                                "matrix": {"seed": list(range(20))}}))
    assert "at most 10000 runs" in _problems(load_campaign, f)
    f.write_text(tomli_w.dumps({"base": str(CASE1), "repeats": 10**6,
                                "matrix": {"seed": [1]}}))
    assert "repeats" in _problems(load_campaign, f)


def test_sanitise():
    assert sanitise("") == "case"
    assert sanitise("x" * 500) == "x" * 120
    assert sanitise("a/../b") == "a-..-b"


def test_campaign_cases_keep_command_paths_of_their_base(tmp_path):
    """A case's scenario is written elsewhere (runs/<case>/scenario.toml): command words that
    name a file beside the base scenario are absolute in the case text."""
    (tmp_path / "my_controller.py").write_text("")
    doc = _doc()
    doc["controller"]["command"] = ["{python}", "my_controller.py"]
    _write(tmp_path, doc, "base.toml")
    f = tmp_path / "c.toml"
    f.write_text(tomli_w.dumps({"base": "base.toml", "matrix": {"seed": [1, 2]}}))
    for case in load_campaign(f).cases:
        assert tomllib.loads(case.text)["controller"]["command"] == \
            ["{python}", str(tmp_path / "my_controller.py")]
