"""Harness: the real PlantLoop (lockstep) with CanPlantPort over a udp_multicast CanLink,
a stand-in plant and recorder, and a controller in its own OS process."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from hil.impair import Copy, Impairment, ImpairmentSpec
from hil.impaired_link import ImpairedLink
from hil.link import Frame
from hil.transports.can.codec import CanCodec
from hil.transports.can.link import CanAddress, CanLink
from hil.transports.can.plant_port import CanPlantPort
from hil.transports.can.session import load_session_binding
from testbench.running.loop import LoopParts, LoopSettings, PlantLoop

ROOT = Path(__file__).resolve().parents[2]
BINDING = ROOT / "fmus" / "rov" / "binding.toml"


class FakePlant:
    """x grows 0.1 m per 10 ms sample from -8; the applied thrust is the set-point (an
    ideal thruster), so a status frame's Thrust is the hand-computable set-point."""

    def __init__(self) -> None:
        self.binding = SimpleNamespace(actuators={})
        self.t = 0.0
        self.inputs: dict[str, float] = {f"thrust_{i}": 0.0 for i in range(1, 7)}
        self.history: list[tuple[float, dict[str, float]]] = []

    def read_state(self) -> dict[str, float]:
        return {"x": round(-8.0 + 10.0 * self.t, 9), "y": 1.0, "z": 2.0, "psi": 1.0,
                "u": 0.5, "v": 0.0, "w": 0.0, "r": 0.0}

    def set_actuators(self, values: dict) -> None:
        self.inputs.update({s.name: float(v) for s, v in values.items()})

    def set_values(self, values: dict) -> None:
        pass

    def get_values(self, names: list[str]) -> list[float]:
        return [self.inputs[n] for n in names]  # applied thrust_i = set-point thrust_i

    def do_step(self, t: float, h: float) -> None:
        self.t = t + h
        self.history.append((self.t, dict(self.inputs)))


@dataclass
class FakeRecorder:
    copies: list[tuple[str, Copy]] = field(default_factory=list)
    inputs_log: list[tuple[float, float, dict]] = field(default_factory=list)
    telemetry_log: list[tuple[float, float, str, float]] = field(default_factory=list)
    events: list[tuple[float, str, str]] = field(default_factory=list)

    def copy(self, direction: str, c: Copy) -> None:
        self.copies.append((direction, c))

    def state(self, t, signals) -> None:
        pass

    def step(self, *args) -> None:
        pass

    def applied(self, t, signals) -> None:
        pass

    def inputs(self, t, sample_t, signals, latency_wall_ms, source="controller") -> None:
        self.inputs_log.append((t, sample_t, dict(signals)))

    def telemetry(self, t, sample_t, name, value) -> None:
        self.telemetry_log.append((t, sample_t, name, value))

    def event(self, t, kind, message, level=0, details=None, **more) -> None:
        self.events.append((t, kind, message))

    def defer(self) -> None:  # lockstep's deferral (Recorder.defer): everything at once here
        pass

    def drain(self, n: int) -> bool:
        return False

    def end_defer(self) -> None:
        pass


class DropWhen(Impairment):
    """Deterministic loss: drops the frames whose meta the predicate picks."""

    def __init__(self, predicate: Callable[[dict], bool]) -> None:
        super().__init__(ImpairmentSpec(), np.random.default_rng(0))
        self.predicate = predicate

    def offer(self, frame: Frame, send_t: float, meta: dict | None = None,
              send_wall: float = 0.0) -> list[Copy]:
        copies = super().offer(frame, send_t, meta, send_wall)
        if meta is not None and self.predicate(meta):
            for c in copies:
                c.deliver_t, c.fate, c.reason = None, "dropped", "test"
        return copies


def null() -> Impairment:
    return Impairment(ImpairmentSpec(), np.random.default_rng(0))


@dataclass
class Bench:
    address: CanAddress
    link: ImpairedLink
    port: CanPlantPort
    plant: FakePlant
    rec: FakeRecorder

    def start(self, argv: list[str]) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, *argv], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)

    def handshake(self, proc: subprocess.Popen, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not self.port.controller_seen:
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, "no CTRL_HEARTBEAT"
            for frame, _ in self.link.intake(0.2):
                self.port.peek(frame)

    def run(self, duration: float, step: float = 0.005, period: float = 0.01,
            timeout: float = 10.0) -> PlantLoop:
        loop = PlantLoop(self.plant, self.port, self.link, self.rec,
                         LoopSettings(step=step, period=period, duration=duration,
                                      clock="lockstep", response_timeout=timeout),
                         LoopParts())
        loop.run()
        return loop


def finish(proc: subprocess.Popen, timeout: float = 20.0) -> tuple[int, dict, str]:
    """Exit code, the endpoint's JSON summary line (if any) and its stderr."""
    out, err = proc.communicate(timeout=timeout)
    lines = [ln for ln in out.splitlines() if ln.startswith("{")]
    return proc.returncode, (json.loads(lines[-1]) if lines else {}), err


@pytest.fixture
def make_bench():
    benches: list[Bench] = []

    def make(to_plant: Impairment | None = None, to_controller: Impairment | None = None,
             **port_kwargs) -> Bench:
        address = CanAddress.fresh()
        session = load_session_binding(BINDING)
        inner = CanLink(address, expected=CanCodec(session.can.dbc).frame_lengths(),
                        record=False)
        rec = FakeRecorder()
        link = ImpairedLink(inner, to_controller or null(), to_plant or null(), rec.copy,
                            clock=lambda: 0.0)
        plant = FakePlant()
        port_kwargs.setdefault("read_outputs", plant.get_values)
        port = CanPlantPort(link, session, events=rec.event, **port_kwargs)
        bench = Bench(address, link, port, plant, rec)
        benches.append(bench)
        return bench

    yield make
    for b in benches:
        b.link.close()
