"""The CAN plant port under hostile frames: SYNCs sent in between, and command frames with any
counter and set-point, random bytes, wrong lengths and unknown IDs delivered to the thruster
nodes. No exception; every frame counted once (the DBC's rejections, or one set-point
verdict); a set-point is applied only if it echoes the newest SYNC sent, and only those
reach the loop. Derandomized, a bounded number of examples; the port is the real one on a
real udp_multicast bus."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from hil.impair import Impairment, ImpairmentSpec
from hil.impaired_link import ImpairedLink
from hil.link import Frame
from hil.plant_port import Command, Telemetry
from hil.transports.can.codec import COUNTER_MODULO
from hil.transports.can.link import CanAddress, CanLink
from hil.transports.can.plant_port import STALE_WINDOW, CanPlantPort
from hil.transports.can.session import SessionProtocol, load_session_binding

ROOT = Path(__file__).resolve().parents[2]
SESSION = load_session_binding(ROOT / "fmus" / "rov" / "binding.toml")
PROTO = SessionProtocol(SESSION)
COMMANDS = sorted(PROTO.command_msgs)
IDS = sorted(PROTO.codec.frame_lengths())
STATE = {"x": -8.0, "y": 1.0, "z": 2.0, "psi": 1.0, "u": 0.0, "v": 0.0, "w": 0.0, "r": 0.0}
FUZZ = settings(max_examples=100, deadline=60_000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow,
                                       HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def address() -> CanAddress:
    return CanAddress.fresh()


@pytest.fixture
def new_port(address: CanAddress) -> Iterator:
    links: list[ImpairedLink] = []

    def make() -> CanPlantPort:
        for link in links:
            link.close()
        links.clear()
        null = ImpairmentSpec()
        link = ImpairedLink(CanLink(address, record=False),
                            Impairment(null, np.random.default_rng(0)),
                            Impairment(null, np.random.default_rng(1)),
                            lambda direction, copy: None, clock=lambda: 0.0)
        links.append(link)
        return CanPlantPort(link, SESSION)

    yield make
    for link in links:
        link.close()


def _command(counter: int, which: int, setpoint: float) -> Frame:
    name = PROTO.command_msgs[COMMANDS[which % len(COMMANDS)]]
    (frame,) = [f for f in PROTO.command_frames(counter, {name: setpoint})
                if f.can_id == PROTO.codec.frame_id(COMMANDS[which % len(COMMANDS)])]
    return frame


OPS = st.lists(st.one_of(
    st.tuples(st.just("sync"), st.integers(1, 4)),
    st.tuples(st.just("set"), st.one_of(st.tuples(st.just("abs"), st.integers(0, 255)),
                                        st.tuples(st.just("rel"), st.integers(-3, 1)),
                                        st.tuples(st.just("rel"), st.integers(-130, -125))),
              st.one_of(st.just(0), st.integers(0, 5)),  # mostly THR1: orders to compare
              st.floats(-650, 650, allow_nan=False)),
    st.tuples(st.just("junk"), st.one_of(st.sampled_from(IDS), st.integers(0, 0x7FF)),
              st.binary(max_size=12)),
), min_size=1, max_size=30)


@FUZZ
@given(st.integers(0, 2 * COUNTER_MODULO), OPS)
def test_set_points_apply_only_for_the_current_sync(new_port, prelude: int, ops: list) -> None:
    """`prelude` SYNCs first (so that echoes 128 and more periods back exist), then frames
    with SYNCs in between."""
    port = new_port()
    sent: dict[int, int] = {}  # counter -> number of the newest SYNC with it
    syncs = 0
    for op in [("sync", prelude), *ops]:
        if op[0] == "sync":
            for _ in range(op[1]):
                port.send_sample(0.01 * syncs, STATE)
                sent[syncs % COUNTER_MODULO] = syncs
                syncs += 1
            port.link.pump_to_controller(float("inf"))
            continue
        if op[0] == "set":  # a counter, or one relative to the newest SYNC's
            (mode, c), which, setpoint = op[1:]
            counter = c if mode == "abs" else (syncs - 1 + c) % COUNTER_MODULO
            frame = _command(counter, which, setpoint)
        else:
            frame = Frame(op[2], op[1])
        d = PROTO.decode(frame)
        before = _counts(port)
        handed: list = []
        port.accept([(frame, time.monotonic())], 0.0)
        port.deliver(0.0, handed.append)
        counted = {k: n - before.get(k, 0) for k, n in _counts(port).items()
                   if n != before.get(k, 0)}
        commands = [h for h in handed if isinstance(h, Command)]
        if d is None:  # garbage: rejected by the DBC, and by the nodes' decoder
            assert counted == {"rejected": 1, "receive_errors": 1} and handed == []
            continue
        if d.message not in PROTO.command_msgs:  # telemetry, a heartbeat, a plant's frame
            assert commands == []
            assert len(counted) <= 1 and sum(counted.values()) <= 1
            assert counted or any(isinstance(h, Telemetry) for h in handed) \
                or PROTO.heartbeat_state(d, "controller") is not None
            continue
        counter = PROTO.counter_of(d)
        age = None if counter not in sent else syncs - 1 - sent[counter]
        (verdict,) = counted  # one verdict, counted once
        event(verdict)  # pytest --hypothesis-show-statistics: how often each was drawn
        assert counted[verdict] == 1
        assert (verdict == "current") == (age == 0)
        assert (verdict == "unmatched") == (age is None or age >= STALE_WINDOW)
        if age == 0:
            assert [round(c.sample_t, 6) for c in commands] == [round(0.01 * (syncs - 1), 6)]
        else:
            assert commands == []


def _counts(port: CanPlantPort) -> dict[str, int]:
    """Every counter a delivered frame can land in, flattened."""
    s = port.stats()
    out = {k: n for k, n in s["setpoints"].items()}
    out["rejected"] = sum(s["rejected"].values())
    out["receive_errors"] = sum(s["receive_errors"].values())
    out["unmatched_telemetry"] = sum(s["unmatched"].values())
    out["unexpected"] = sum(s["unexpected"].values())
    return out
