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

import difflib
import math
from dataclasses import dataclass, field

from hil.errors import Problem
from hil.transports.can.thruster_nodes import KINDS, NodeSettings, ThrusterFault

SECTIONS = ("thruster_nodes", "thruster_faults")
_NODE_KEYS = {"status_hz", "timeout"}
_FAULT_KEYS = {"node", "kind", "scale", "start", "end"}


@dataclass(frozen=True)
class ThrusterConfig:
    """Node settings (one per node) and the scheduled faults."""

    settings: tuple[NodeSettings, ...] = ()
    faults: tuple[ThrusterFault, ...] = field(default_factory=tuple)


def _number(value: object) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def parse_thruster_config(doc: dict, file: str, n_nodes: int = 6,
                          thrust_max: float = 500.0) -> tuple[ThrusterConfig, list[Problem]]:
    """Read both sections of a scenario document; absent sections mean the defaults.

    The config holds only entries without problems; with any problem the caller reports
    them all and does not run.
    """
    problems: list[Problem] = []

    def bad(key: str, value: object, expected: str) -> None:
        problems.append(Problem(file, key, value, expected))

    settings = _nodes(doc.get("thruster_nodes"), n_nodes, thrust_max, bad)
    faults = []
    raw = doc.get("thruster_faults")
    if raw is not None and not isinstance(raw, list):
        bad("thruster_faults", raw, "an array of tables ([[thruster_faults]] entries)")
        raw = []
    for i, entry in enumerate(raw or []):
        key = f"thruster_faults[{i}]"
        if not isinstance(entry, dict):
            bad(key, entry, "a table ([[thruster_faults]] entry)")
            continue
        fault = _fault(key, i, entry, n_nodes, thrust_max, bad)
        if fault is not None:
            faults.append(fault)
    _overlaps(faults, bad)
    return ThrusterConfig(tuple(settings), tuple(faults)), problems


def _nodes(table: object, n: int, thrust_max: float, bad) -> list[NodeSettings]:
    base = NodeSettings(thrust_max=thrust_max)
    if table is None:
        return [base] * n
    if not isinstance(table, dict):
        bad("thruster_nodes", table, "a table (status_hz, timeout)")
        return [base] * n
    for extra in sorted(set(table) - _NODE_KEYS):
        hint = difflib.get_close_matches(extra, _NODE_KEYS, n=1)
        bad(f"thruster_nodes.{extra}", table[extra],
            f"one of the keys {sorted(_NODE_KEYS)}" + (f" (did you mean '{hint[0]}'?)"
                                                       if hint else ""))
    rates = table.get("status_hz", base.status_hz)
    if _number(rates):
        rates = [rates] * n
    if (not isinstance(rates, list) or len(rates) != n
            or not all(_number(r) and r >= 0 for r in rates)):
        bad("thruster_nodes.status_hz", table.get("status_hz"),
            f"a rate >= 0 in Hz (0: answers only), or a list of {n} of them")
        rates = [base.status_hz] * n
    timeout = table.get("timeout")
    if timeout is not None and not (_number(timeout) and timeout > 0):
        bad("thruster_nodes.timeout", timeout, "a positive number of seconds")
        timeout = None
    return [NodeSettings(status_hz=float(r), thrust_max=thrust_max,
                         timeout=None if timeout is None else float(timeout)) for r in rates]


def _fault(key: str, i: int, entry: dict, n: int, thrust_max: float,
           bad) -> ThrusterFault | None:
    ok = True
    for extra in sorted(set(entry) - _FAULT_KEYS):
        hint = difflib.get_close_matches(extra, _FAULT_KEYS, n=1)
        bad(f"{key}.{extra}", entry[extra], f"one of the keys {sorted(_FAULT_KEYS)}"
            + (f" (did you mean '{hint[0]}'?)" if hint else ""))
        ok = False
    node = entry.get("node")
    if not isinstance(node, int) or isinstance(node, bool) or not 1 <= node <= n:
        bad(f"{key}.node", node, f"a thruster number 1..{n} (THR1..THR{n})")
        ok = False
    kind = entry.get("kind")
    if kind not in KINDS:
        hint = difflib.get_close_matches(str(kind), KINDS, n=1)
        bad(f"{key}.kind", kind, f"one of {list(KINDS)}"
            + (f" (did you mean '{hint[0]}'?)" if hint else ""))
        ok = False
    scale = entry.get("scale")
    if kind == "degraded":
        if not (_number(scale) and 0 < scale < 1):
            bad(f"{key}.scale", scale, f"a fraction 0 < scale < 1 of thrust_max "
                f"({thrust_max:g} N; 0.5 -> {0.5 * thrust_max:g} N; a dead node is kind "
                "'dead')")
            ok = False
    elif scale is not None and kind in KINDS:
        bad(f"{key}.scale", scale, f"no scale for kind '{kind}' (only 'degraded' takes one)")
        ok = False
    start = entry.get("start", 0.0)
    if not (_number(start) and start >= 0):
        bad(f"{key}.start", start, "a time >= 0 s")
        ok = False
    end = entry.get("end", math.inf)
    if not (_number(end) or end == math.inf) or (_number(start) and _number(end)
                                                 and end <= start):
        bad(f"{key}.end", end, f"a time after start ({start!r} s), or no end")
        ok = False
    if not ok:
        return None
    return ThrusterFault(node, kind, float(start), float(end),
                         float(scale) if kind == "degraded" else 1.0, i)


def _overlaps(faults: list[ThrusterFault], bad) -> None:
    """One fault at a time per node: overlapping ones would hide each other."""
    by_node: dict[int, list[ThrusterFault]] = {}
    for f in faults:
        by_node.setdefault(f.node, []).append(f)
    for node_faults in by_node.values():
        node_faults.sort(key=lambda f: f.start)
        for a, b in zip(node_faults, node_faults[1:], strict=False):
            if b.start < a.end:
                bad(f"thruster_faults[{b.index}].start", b.start,
                    f"a start at or after the end ({a.end:g} s) of thruster_faults[{a.index}] "
                    f"on the same node {b.node}")
