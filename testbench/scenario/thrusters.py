"""Scenario schema for the CAN thruster nodes: [thruster_nodes] and [[thruster_faults]].

    [thruster_nodes]            # optional; the node model of hil/transports/can/thruster_nodes.py
    status_hz = 10.0            # own status rate, Hz of sample time (or one per node: [..6])
    timeout = 0.5               # optional: s without a command -> thruster stopped

    [[thruster_faults]]
    node = 3                    # THR3 (1..6)
    kind = "degraded"           # dead | stuck | degraded
    scale = 0.5                 # degraded only: 0 < scale < 1 of thrust_max (0.5 -> 250 N)
    start = 10.0                # s (default 0)
    end = 60.0                  # s (default: to the end of the run)

Tables in, a `ThrusterConfig` out, and every problem at once, each naming the file, the
dotted key with its array index (`thruster_faults[1].kind`), the value and what was
expected (the house style of testbench/scenario/faults.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hil.errors import Problem
from hil.transports.can.thruster_nodes import KINDS, NodeSettings, ThrusterFault
from testbench.scenario.problems import Problems, is_number

SECTIONS = ("thruster_nodes", "thruster_faults")
_NODE_KEYS = {"status_hz", "timeout"}
_FAULT_KEYS = {"node", "kind", "scale", "start", "end"}


@dataclass(frozen=True)
class ThrusterConfig:
    """Node settings (one per node) and the scheduled faults."""

    settings: tuple[NodeSettings, ...] = ()
    faults: tuple[ThrusterFault, ...] = field(default_factory=tuple)


def parse_thruster_config(doc: dict, file: str, n_nodes: int = 6,
                          thrust_max: float = 500.0) -> tuple[ThrusterConfig, list[Problem]]:
    """Read both sections of a scenario document; absent sections mean the defaults.

    The config holds only entries without problems; with any problem the caller reports
    them all and does not run.
    """
    c = Problems(file)
    settings = _nodes(doc.get("thruster_nodes"), n_nodes, thrust_max, c)
    faults = []
    raw = doc.get("thruster_faults")
    if raw is not None and not isinstance(raw, list):
        c.bad("thruster_faults", raw, "an array of tables ([[thruster_faults]] entries)")
        raw = []
    for i, entry in enumerate(raw or []):
        key = f"thruster_faults[{i}]"
        if not isinstance(entry, dict):
            c.bad(key, entry, "a table ([[thruster_faults]] entry)")
            continue
        fault = _fault(key, i, entry, n_nodes, thrust_max, c)
        if fault is not None:
            faults.append(fault)
    _overlaps(faults, c)
    return ThrusterConfig(tuple(settings), tuple(faults)), c.problems


def _nodes(table: object, n: int, thrust_max: float, c: Problems) -> list[NodeSettings]:
    base = NodeSettings(thrust_max=thrust_max)
    if table is None:
        return [base] * n
    if not isinstance(table, dict):
        c.bad("thruster_nodes", table, "a table (status_hz, timeout)")
        return [base] * n
    c.unknown(table, _NODE_KEYS, "thruster_nodes", suggest=True)
    rates = table.get("status_hz", base.status_hz)
    if is_number(rates):
        rates = [rates] * n
    if (not isinstance(rates, list) or len(rates) != n
            or not all(is_number(r) and r >= 0 for r in rates)):
        c.bad("thruster_nodes.status_hz", table.get("status_hz"),
              f"a rate >= 0 in Hz (0: answers only), or a list of {n} of them")
        rates = [base.status_hz] * n
    timeout = table.get("timeout")
    if timeout is not None and not (is_number(timeout) and timeout > 0):
        c.bad("thruster_nodes.timeout", timeout, "a positive number of seconds")
        timeout = None
    return [NodeSettings(status_hz=float(r), thrust_max=thrust_max,
                         timeout=None if timeout is None else float(timeout)) for r in rates]


def _fault(key: str, i: int, entry: dict, n: int, thrust_max: float,
           c: Problems) -> ThrusterFault | None:
    ok = c.unknown(entry, _FAULT_KEYS, key, suggest=True)
    node = entry.get("node")
    if not isinstance(node, int) or isinstance(node, bool) or not 1 <= node <= n:
        c.bad(f"{key}.node", node, f"a thruster number 1..{n} (THR1..THR{n})")
        ok = False
    kind = c.one_of(f"{key}.kind", entry.get("kind"), KINDS, suggest=True)
    ok = ok and kind is not None
    scale = entry.get("scale")
    if kind == "degraded":
        if not (is_number(scale) and 0 < scale < 1):
            c.bad(f"{key}.scale", scale, f"a fraction 0 < scale < 1 of thrust_max "
                  f"({thrust_max:g} N; 0.5 -> {0.5 * thrust_max:g} N; a dead node is kind "
                  "'dead')")
            ok = False
    elif scale is not None and kind is not None:
        c.bad(f"{key}.scale", scale, f"no scale for kind '{kind}' (only 'degraded' takes one)")
        ok = False
    start = entry.get("start", 0.0)
    if not (is_number(start) and start >= 0):
        c.bad(f"{key}.start", start, "a time >= 0 s")
        ok = False
    end = entry.get("end", math.inf)
    if not (is_number(end) or end == math.inf) or (is_number(start) and is_number(end)
                                                   and end <= start):
        c.bad(f"{key}.end", end, f"a time after start ({start!r} s), or no end")
        ok = False
    # ok is False whenever node or kind is wrong: their checks here only tell the type checker
    if not ok or not isinstance(node, int) or kind is None:
        return None
    return ThrusterFault(node, kind, float(start), float(end),
                         float(scale) if kind == "degraded" and scale is not None else 1.0, i)


def _overlaps(faults: list[ThrusterFault], c: Problems) -> None:
    """One fault at a time per node: overlapping ones would hide each other."""
    by_node: dict[int, list[ThrusterFault]] = {}
    for f in faults:
        by_node.setdefault(f.node, []).append(f)
    for node_faults in by_node.values():
        node_faults.sort(key=lambda f: f.start)
        for a, b in zip(node_faults, node_faults[1:], strict=False):
            if b.start < a.end:
                c.bad(f"thruster_faults[{b.index}].start", b.start,
                      f"a start at or after the end ({a.end:g} s) of thruster_faults[{a.index}] "
                      f"on the same node {b.node}")
