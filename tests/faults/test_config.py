"""The fault schema: a valid scenario parses; every problem names file, key, value, expected."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from types import SimpleNamespace

import pytest
from fmpy import read_model_description

from fmus.build import ensure_fmu
from hil.binding import Binding, Signal
from hil.faults import Event
from testbench.scenario.faults import check_tunable, parse_faults

FILE = "scen.toml"

BRIEF = """
[[actuator_faults]]
signal = "tau_u"
kind = "saturation"
limits = [-0.8, 0.8]
start = 10.0
end = 30.0

[[actuator_faults]]
signal = "tau_r"
kind = "lag"
tau_s = 0.3

[[actuator_faults]]
signal = "tau_r"
kind = "stuck"
start = 40

[[sensor_faults]]
signal = "x"
kind = "noise"
sigma = 0.05
start = 0.0
end = 60.0

[[sensor_faults]]
signal = "psi"
kind = "reduced_rate"
rate_hz = 2

[[events]]
t = 30.0
signal = "actuators.tau_u"
action = "gain"
value = 0.6
duration = 5.0

[[events]]
t = 20
signal = "parameters.wind_gain"
action = "ramp"
value = 2.0
duration = 5.0
"""


def signals(group: str, names: list[str]) -> dict[str, Signal]:
    return {n: Signal(n, group, n, channel=i if group == "actuators" else -1)
            for i, n in enumerate(names)}


BINDING = Binding(path=Path("binding.toml"), fmu="hovercraft", fmi_version=2,
                  vehicle="surface_boat",
                  state=signals("state", ["x", "y", "psi", "u", "v", "r"]),
                  actuators=signals("actuators", ["tau_u", "tau_r"]),
                  parameters={"uncertainty": Signal("uncertainty", "parameters", "uncertainty"),
                              "wind_gain": Signal("wind_gain", "parameters", "wind_gain"),
                              "gust": Signal("gust", "parameters", "wind_on")})


def problems(doc: dict | str) -> list[str]:
    if isinstance(doc, str):
        doc = tomllib.loads(doc)
    fs, found = parse_faults(doc, FILE, BINDING, seed=1)
    return [str(p) for p in found]


def test_the_documented_example_parses():
    fs, found = parse_faults(tomllib.loads(BRIEF), FILE, BINDING, seed=5)
    assert found == [] and fs.seed == 5
    sat, lag, stuck, noise, rate = fs.faults
    assert (sat.source, sat.index, sat.signal, sat.kind, sat.limits, sat.start, sat.end) == \
        ("actuator_faults", 0, "tau_u", "saturation", (-0.8, 0.8), 10.0, 30.0)
    assert lag.tau == 0.3 and lag.start == 0.0 and lag.end == math.inf
    assert stuck.value is None and stuck.start == 40.0
    assert (noise.source, noise.index, noise.sigma) == ("sensor_faults", 0, 0.05)
    assert (rate.index, rate.rate_hz) == (1, 2.0)
    gain, ramp = fs.events
    assert gain == Event(0, 30.0, "actuators", "tau_u", "gain", 0.6, 5.0, "tau_u")
    assert (ramp.group, ramp.signal, ramp.var, ramp.duration) == \
        ("parameters", "wind_gain", "wind_gain", 5.0)
    assert fs.parameter_vars == ["wind_gain"]


def test_no_sections_no_faults():
    fs, found = parse_faults({"name": "x"}, FILE, BINDING, seed=0)
    assert not fs and found == []


def test_a_parameter_event_carries_the_fmu_variable():
    fs, _ = parse_faults({"events": [{"t": 1, "signal": "parameters.gust", "action": "set",
                                      "value": 0}]}, FILE, BINDING, 0)
    assert fs.events[0].var == "wind_on"
    assert fs.parameters(1.0, {"wind_on": 1.0}) == {"wind_on": 0.0}


def fault(**kw) -> dict:
    return {"actuator_faults": [{"signal": "tau_u", "kind": "bias", "value": 0.1} | kw]}


def sensor(**kw) -> dict:
    return {"sensor_faults": [{"signal": "x", "kind": "noise", "sigma": 0.1} | kw]}


def event(**kw) -> dict:
    return {"events": [{"t": 1.0, "signal": "actuators.tau_u", "action": "set", "value": 0.0}
                       | kw]}


def drop(d: dict, key: str) -> dict:
    section, (entry,) = next(iter(d.items()))
    return {section: [{k: v for k, v in entry.items() if k != key}]}


F = FILE
ACT_NAMES = "['tau_r', 'tau_u']"
CASES = [
    # actuator faults
    (fault(signal="tau_x"), f"{F}: actuator_faults[0].signal = 'tau_x': expected an actuator "
     f"signal of the binding, one of {ACT_NAMES} (closest: tau_u, tau_r)"),
    (drop(fault(), "signal"), f"{F}: actuator_faults[0].signal = missing: expected an "
     f"actuator signal of the binding, one of {ACT_NAMES}"),
    (fault(signal="x"), f"{F}: actuator_faults[0].signal = 'x': expected an actuator signal"),
    (fault(kind="wobble"), f"{F}: actuator_faults[0].kind = 'wobble': expected one of "
     "['saturation', 'rate_limit', 'bias', 'gain', 'stuck', 'lag']"),
    (fault(kind="dropout"), f"{F}: actuator_faults[0].kind = 'dropout': expected one of"),
    (fault(kind="saturation", value=None, limits=[1.0, -1.0]),
     f"{F}: actuator_faults[0].limits = [1.0, -1.0]: expected [min, max] with min <= max"),
    (fault(kind="saturation", value=None, limits=[0, "a"]),
     f"{F}: actuator_faults[0].limits = [0, 'a']: expected [min, max], two numbers"),
    (fault(kind="saturation", value=None),
     f"{F}: actuator_faults[0].limits = missing: expected [min, max], two numbers"),
    (fault(kind="rate_limit", value=None, rate=-2),
     f"{F}: actuator_faults[0].rate = -2: expected a rate > 0 in units/s"),
    (fault(kind="lag", value=None, tau_s=0),
     f"{F}: actuator_faults[0].tau_s = 0: expected a time constant > 0 s"),
    (fault(kind="lag", value=None),
     f"{F}: actuator_faults[0].tau_s = missing: expected a time constant > 0 s"),
    (fault(value="big"), f"{F}: actuator_faults[0].value = 'big': expected a number"),
    (fault(value=True), f"{F}: actuator_faults[0].value = True: expected a number"),
    (drop(fault(kind="gain"), "value"),
     f"{F}: actuator_faults[0].value = missing: expected a number"),
    (fault(kind="stuck", value="x"), f"{F}: actuator_faults[0].value = 'x': expected a number "
     "(or none: the value at the start)"),
    (fault(start=-1.0), f"{F}: actuator_faults[0].start = -1.0: expected a time >= 0 s"),
    (fault(start=5.0, end=5.0), f"{F}: actuator_faults[0].end = 5.0: expected a time after "
     "start = 5 s"),
    (fault(start=5.0, end=2.0), f"{F}: actuator_faults[0].end = 2.0: expected a time after"),
    (fault(end="never"), f"{F}: actuator_faults[0].end = 'never': expected a time in s after "
     "start"),
    (fault(sigma=0.1), f"{F}: actuator_faults[0].sigma = 0.1: expected one of the keys "
     "['end', 'kind', 'signal', 'start', 'value'] for kind 'bias'"),
    ({"actuator_faults": {"signal": "tau_u"}}, f"{F}: actuator_faults = {{'signal': 'tau_u'}}: "
     "expected an array of tables ([[actuator_faults]] entries)"),
    ({"actuator_faults": [3]}, f"{F}: actuator_faults[0] = 3: expected a table "
     "([[actuator_faults]] entry)"),
    # sensor faults
    (sensor(signal="xx"), f"{F}: sensor_faults[0].signal = 'xx': expected a state signal of "
     "the binding, one of ['psi', 'r', 'u', 'v', 'x', 'y'] (closest: x)"),
    (sensor(kind="lag"), f"{F}: sensor_faults[0].kind = 'lag': expected one of "
     "['noise', 'bias', 'dropout', 'reduced_rate']"),
    (sensor(sigma=-0.1), f"{F}: sensor_faults[0].sigma = -0.1: expected a standard deviation "
     ">= 0"),
    (drop(sensor(), "sigma"), f"{F}: sensor_faults[0].sigma = missing: expected a standard "
     "deviation >= 0"),
    (sensor(kind="reduced_rate", sigma=None, rate_hz=0),
     f"{F}: sensor_faults[0].rate_hz = 0: expected an update rate > 0 Hz"),
    (sensor(kind="dropout", sigma=None, rate_hz=3),
     f"{F}: sensor_faults[0].rate_hz = 3: expected one of the keys "
     "['end', 'kind', 'signal', 'start'] for kind 'dropout'"),
    (sensor(start=3.0, end=1.0), f"{F}: sensor_faults[0].end = 1.0: expected a time after "
     "start = 3 s"),
    # events
    (event(t=-0.5), f"{F}: events[0].t = -0.5: expected a time >= 0 s"),
    (drop(event(), "t"), f"{F}: events[0].t = missing: expected a time >= 0 s"),
    (event(action="override"), f"{F}: events[0].action = 'override': expected one of "
     "['set', 'bias', 'gain', 'ramp']"),
    (drop(event(), "value"), f"{F}: events[0].value = missing: expected a number"),
    (event(action="ramp"), f"{F}: events[0].duration = missing: expected a ramp time > 0 s"),
    (event(action="ramp", duration=0), f"{F}: events[0].duration = 0: expected a ramp time "
     "> 0 s"),
    (event(duration=-1.0), f"{F}: events[0].duration = -1.0: expected a time > 0 s (or none: "
     "to the end)"),
    (event(signal="tau_u"), f"{F}: events[0].signal = 'tau_u': expected group.name, e.g. "
     "\"actuators.tau_u\", with group one of ['actuators', 'state', 'parameters'] "
     "(closest: actuators.tau_u)"),
    (event(signal="inputs.tau_u"), f"{F}: events[0].signal = 'inputs.tau_u': expected "
     "group.name"),
    (event(signal="actuators.tau"), f"{F}: events[0].signal = 'actuators.tau': expected an "
     "actuator signal of the binding, one of ['actuators.tau_r', 'actuators.tau_u'] "
     "(closest: actuators.tau_u, actuators.tau_r)"),
    (event(signal="state.phi"), f"{F}: events[0].signal = 'state.phi': expected a state "
     "signal of the binding"),
    (event(signal="parameters.wind"), f"{F}: events[0].signal = 'parameters.wind': expected "
     "a parameter of the binding, one of ['parameters.gust', 'parameters.uncertainty', "
     "'parameters.wind_gain'] (closest: parameters.wind_gain)"),
    (event(signal=7), f"{F}: events[0].signal = 7: expected group.name"),
    (event(when=3), f"{F}: events[0].when = 3: expected one of the keys "
     "['action', 'duration', 'signal', 't', 'value']"),
    ({"events": "soon"}, f"{F}: events = 'soon': expected an array of tables ([[events]] "
     "entries)"),
]


@pytest.mark.parametrize("doc, message", CASES, ids=[m.split(": ")[1] for _, m in CASES])
def test_each_problem_names_file_key_value_and_expectation(doc, message):
    doc = {s: [{k: v for k, v in e.items() if v is not None} for e in entries]
           if isinstance(entries, list) and all(isinstance(e, dict) for e in entries)
           else entries for s, entries in doc.items()}
    found = problems(doc)
    assert any(p.startswith(message) for p in found), found
    assert len(found) == 1, found


def test_all_problems_at_once_in_file_order():
    found = problems("""
[[actuator_faults]]
signal = "tau_x"
kind = "lag"
tau_s = -1
start = 3
end = 1

[[sensor_faults]]
signal = "x"
kind = "noise"
sigma = -2

[[sensor_faults]]
signal = "y"
kind = "dropout"

[[events]]
t = -1
signal = "state.q"
action = "scale"
value = "a"
""")
    keys = [p.split(" = ")[0].removeprefix(f"{FILE}: ") for p in found]
    assert keys == ["actuator_faults[0].signal", "actuator_faults[0].end",
                    "actuator_faults[0].tau_s", "sensor_faults[0].sigma", "events[0].t",
                    "events[0].action", "events[0].value", "events[0].signal"]


def test_only_valid_entries_reach_the_fault_set():
    fs, found = parse_faults({"sensor_faults": [{"signal": "x", "kind": "bias", "value": 1},
                                                {"signal": "q", "kind": "bias", "value": 1}]},
                             FILE, BINDING, 0)
    assert len(found) == 1 and [f.index for f in fs.faults] == [0]


# --- tunable parameters (after the FMU is loaded) ------------------------------------------

def var(name: str, causality: str, variability: str) -> SimpleNamespace:
    return SimpleNamespace(name=name, causality=causality, variability=variability)


def parameter_events(*names: str) -> tuple[Event, ...]:
    doc = {"events": [{"t": 1, "signal": f"parameters.{n}", "action": "set", "value": 0}
                      for n in names]
           + [{"t": 1, "signal": "actuators.tau_u", "action": "set", "value": 0}]}
    fs, found = parse_faults(doc, FILE, BINDING, 0)
    assert found == []
    return fs.events


def test_check_tunable_against_a_model_description():
    md = SimpleNamespace(modelVariables=[
        var("uncertainty", "parameter", "fixed"), var("wind_gain", "parameter", "tunable"),
        var("wind_on", "input", "discrete")])
    assert check_tunable(parameter_events("wind_gain", "gust"), BINDING, md, FILE) == []
    (p,) = check_tunable(parameter_events("wind_gain", "uncertainty"), BINDING, md, FILE)
    assert str(p) == (f"{FILE}: events[1].signal = 'parameters.uncertainty': expected a "
                      "tunable parameter or an input (the FMU declares uncertainty causality "
                      "'parameter', variability 'fixed'; tunable in the binding: gust, "
                      "wind_gain)")
    md = SimpleNamespace(modelVariables=[var("wind_gain", "parameter", "tunable")])
    (p,) = check_tunable(parameter_events("gust"), BINDING, md, FILE)
    assert "events[0].signal = 'parameters.gust'" in str(p) and "'wind_on'" in str(p)


@pytest.mark.parametrize("version", [2, 3])
def test_check_tunable_on_the_built_hovercraft(version):
    md = read_model_description(str(ensure_fmu("hovercraft", version)))
    assert check_tunable(parameter_events("wind_gain", "gust"), BINDING, md, FILE) == []
    (p,) = check_tunable(parameter_events("uncertainty"), BINDING, md, FILE)
    assert "variability 'fixed'" in str(p)
