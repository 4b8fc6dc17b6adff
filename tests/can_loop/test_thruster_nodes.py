"""Thruster nodes: the node model and the dead / stuck / degraded faults, against hand values,
alone and behind CanPlantPort (status frames, the Command the loop gets)."""

from __future__ import annotations

import math
import time

import pytest

from hil.plant_port import Command
from hil.transports.can.thruster_nodes import NodeSettings, ThrusterFault, ThrusterNode
from testbench.scenario.thrusters import parse_thruster_config

STATE = {"x": -8.0, "y": 1.0, "z": 2.0, "psi": 1.0, "u": 0.0, "v": 0.0, "w": 0.0, "r": 0.0}


def node(*faults: ThrusterFault, **settings) -> ThrusterNode:
    return ThrusterNode(3, "thrust_3", "THR3_STATUS", NodeSettings(**settings), list(faults))


def test_node_model_hand_values() -> None:
    n = node()
    n.command(0.0, 125.0, True, 7)
    s = n.status(0.0, 125.0)
    # rpm = 3500 sqrt(125 / 500) = 1750; I = 0.5 + 59.5 (0.25)^1.5 = 7.9375 A
    assert s["Rpm"] == pytest.approx(1750.0) and s["Current"] == pytest.approx(7.9375)
    assert s["Temperature"] == 10.0 and s["Counter"] == 7 and s["FaultSaturated"] == 0
    assert node().settings.rpm(-500.0) == pytest.approx(-3500.0)
    # 60 s at 500 N (60 A): theta -> 10 + 60 (1 - e^-1) = 47.93 degC
    hot = node()
    hot.command(0.0, 500.0, True, 0)
    hot.status(0.0, 500.0)
    assert hot.status(60.0, 500.0)["Temperature"] == pytest.approx(10 + 60 * (1 - math.exp(-1)))
    # beyond the limit: the FMU saturates, the node says so
    n.command(0.1, 600.0, True, 8)
    assert n.output(0.1) == 600.0 and n.status(0.1, 500.0)["FaultSaturated"] == 1
    n.command(0.2, 100.0, False, 9)  # Enable = 0: thruster off
    assert n.output(0.2) == 0.0


def test_dead_stuck_degraded() -> None:
    dead = node(ThrusterFault(3, "dead", 1.0, 2.0))
    dead.command(0.5, 200.0, True, 1)
    assert dead.output(0.5) == 200.0
    assert not dead.command(1.0, 300.0, True, 2)  # it neither acts nor answers
    assert dead.output(1.5) == 0.0 and dead.status(1.5, 0.0) is None
    assert dead.output(2.0) == 0.0  # back up at 0 until the next command
    assert dead.command(2.0, 50.0, True, 3) and dead.output(2.0) == 50.0

    stuck = node(ThrusterFault(3, "stuck", 1.0, 2.0))
    stuck.command(0.5, 100.0, True, 1)
    stuck.command(1.0, 300.0, True, 2)
    assert stuck.output(1.5) == 100.0 and stuck.status(1.5, 100.0)["Counter"] == 2
    assert stuck.output(2.0) == 300.0  # released: the newest set-point again

    weak = node(ThrusterFault(3, "degraded", 0.0, scale=0.5))
    weak.command(0.0, 400.0, True, 1)
    assert weak.output(0.0) == 250.0 and weak.status(0.0, 250.0)["FaultSaturated"] == 1
    weak.command(0.1, -200.0, True, 2)
    assert weak.output(0.1) == -200.0 and weak.status(0.1, -200.0)["FaultSaturated"] == 0


def test_timeout_stops_the_thruster() -> None:
    n = node(timeout=0.5)
    n.command(0.0, 100.0, True, 0)
    assert n.output(0.5) == 100.0 and n.output(0.51) == 0.0
    assert n.status(0.51, 0.0)["FaultTimeout"] == 1


def _answer(bench, t: float, thrusts: dict[str, float]) -> list:
    """SYNC at t, then the controller's six commands delivered at t; returns the items."""
    bench.port.send_sample(t, STATE)
    counter = bench.port.sync.value
    frames = bench.port.proto.command_frames(counter, thrusts)
    bench.port.accept([(f, time.monotonic()) for f in frames], t)
    items: list = []
    bench.port.deliver(t, items.append)
    return items


def _statuses(bench, t: float) -> dict[str, dict]:
    out = {}
    while (c := bench.link.next_to_controller(t)) is not None:
        if c.meta["msg_type"].endswith("_STATUS"):
            out[c.meta["msg_type"]] = c.meta["fields"]
    return out


def test_faults_behind_the_port(make_bench) -> None:
    faults = [ThrusterFault(1, "dead", 0.1), ThrusterFault(2, "stuck", 0.1),
              ThrusterFault(3, "degraded", 0.0, scale=0.5)]
    bench = make_bench(thruster_faults=faults, read_outputs=None,
                       node_settings=NodeSettings(status_hz=0.0))
    cmd = {f"thrust_{i}": 100.0 * i for i in range(1, 7)}
    (first,) = _answer(bench, 0.0, cmd)
    assert isinstance(first, Command)
    got = {s.name: v for s, v in first.values.items()}
    assert got == {"thrust_1": 100.0, "thrust_2": 200.0, "thrust_3": 250.0,
                   "thrust_4": 400.0, "thrust_5": 500.0, "thrust_6": 600.0}
    st = _statuses(bench, 0.0)
    assert len(st) == 6 and st["THR3_STATUS"]["FaultSaturated"] == 1
    assert st["THR3_STATUS"]["Thrust"] == pytest.approx(250.0)
    assert st["THR3_STATUS"]["Rpm"] == pytest.approx(2475.0)  # 3500 sqrt(0.5), 1 rpm raw
    assert st["THR6_STATUS"]["FaultSaturated"] == 1  # 600 N > 500 N
    (second,) = _answer(bench, 0.1, {k: v + 10.0 for k, v in cmd.items()})
    got = {s.name: v for s, v in second.values.items()}
    assert got["thrust_1"] == 0.0  # dead: forced 0 although its frame came
    assert got["thrust_2"] == 200.0  # stuck at the set-point it had
    assert got["thrust_4"] == 410.0
    st = _statuses(bench, 0.1)
    assert "THR1_STATUS" not in st and len(st) == 5  # a dead node is silent
    kinds = [k for _, k, _ in bench.rec.events]
    assert kinds.count("thruster_fault") == 3


def test_periodic_status_at_the_node_rate(make_bench) -> None:
    bench = make_bench(node_settings=NodeSettings(status_hz=20.0))
    for k in range(21):  # 0 .. 0.1 s in 5 ms steps, no commands at all
        bench.port.deliver(k * 0.005, lambda item: None)
    assert bench.port.status_sent == 6 * 3  # t = 0, 0.05, 0.1


def test_thruster_config_parser() -> None:
    doc = {"thruster_nodes": {"status_hz": 5.0, "timeout": 0.5},
           "thruster_faults": [{"node": 3, "kind": "degraded", "scale": 0.5, "start": 10.0,
                                "end": 60.0}, {"node": 1, "kind": "dead"}]}
    cfg, problems = parse_thruster_config(doc, "s.toml")
    assert problems == []
    assert cfg.faults[0] == ThrusterFault(3, "degraded", 10.0, 60.0, 0.5, 0)
    assert cfg.faults[1].end == math.inf and cfg.settings[0].timeout == 0.5
    bad = {"thruster_nodes": {"status_hz": [1.0, 2.0], "rate": 1},
           "thruster_faults": [{"node": 7, "kind": "degarded"},
                               {"node": 2, "kind": "degraded", "scale": 1.5},
                               {"node": 2, "kind": "stuck", "scale": 0.5, "start": 5,
                                "end": 4},
                               {"node": 4, "kind": "dead", "start": 0, "end": 10},
                               {"node": 4, "kind": "stuck", "start": 5}]}
    _, problems = parse_thruster_config(bad, "s.toml")
    keys = {p.key for p in problems}
    assert keys == {"thruster_nodes.status_hz", "thruster_nodes.rate",
                    "thruster_faults[0].node", "thruster_faults[0].kind",
                    "thruster_faults[1].scale", "thruster_faults[2].scale",
                    "thruster_faults[2].end", "thruster_faults[4].start"}
    assert any("did you mean 'degraded'" in p.expected for p in problems)
