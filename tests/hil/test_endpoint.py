"""The one controller-side serve loop (`hil.endpoint.ControllerEndpoint`), tested once for
both transports: each endpoint's own decode and answer hooks on real encoded frames, fed
one at a time by a scripted link, so the loop's rules are checked exactly: BOOT before the
first sample, each sample newer than any answered is answered once (a repeat, a time within
half a microsecond and an older sample are not), POWEROFF ends `serve` with exit code 0."""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from pathlib import Path

import pytest

from hil.endpoint import LIFELINE_ENV
from hil.link import Frame, Link
from hil.transports.can.endpoint import CanControllerEndpoint
from hil.transports.can.session import (
    CTRL_BOOT,
    PLANT_POWEROFF,
    SessionProtocol,
    load_session_binding,
)
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.endpoint import ControllerEndpoint

ROOT = Path(__file__).parents[2]
HOVERCRAFT = ROOT / "fmus" / "hovercraft" / "binding.toml"
ROV = ROOT / "fmus" / "rov" / "binding.toml"
TIMES = [0.1, 0.1, 0.1 + 1e-7, 0.05, 0.2]  # answered: 0.1 and 0.2; three skipped


class ScriptedLink(Link):
    """Hands out one scripted frame per receive, with a quiet receive after each (so the
    endpoint takes each sample on its own), and keeps what the endpoint sends."""

    def __init__(self, frames: list[Frame]) -> None:
        super().__init__()
        self.script: list[Frame | None] = [x for f in frames for x in (f, None)]
        self.sent: list[Frame] = []

    def send(self, frame: Frame) -> None:
        self.sent.append(frame)

    def _recv_internal(self, timeout: float | None) -> Frame | None:
        return self.script.pop(0) if self.script else None

    def _close(self) -> None:
        pass


def _mavlink() -> tuple[ControllerEndpoint, list[Frame], Callable[[Frame], bool]]:
    ep = ControllerEndpoint("udp:127.0.0.1:9", HOVERCRAFT, idle_timeout=2.0)
    plant = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)
    state = dict.fromkeys(("x", "y", "psi", "u", "v", "r"), 0.0)
    bye = mc.heartbeat("surface_boat")
    bye.system_status = mc.mav.MAV_STATE_POWEROFF
    frames = [plant.encode(mc.odometry(t, state)) for t in TIMES] + [plant.encode(bye)]

    def is_boot(frame: Frame) -> bool:
        msgs = plant.decode(frame)
        return bool(msgs) and msgs[0].get_type() == "HEARTBEAT" \
            and msgs[0].system_status == mc.mav.MAV_STATE_BOOT
    return ep, frames, is_boot


def _can() -> tuple[CanControllerEndpoint, list[Frame], Callable[[Frame], bool]]:
    ep = CanControllerEndpoint("can:virtual:t_endpoint_loop", ROV, idle_timeout=2.0)
    proto = SessionProtocol(load_session_binding(ROV))
    nav = dict.fromkeys(("x", "y", "z", "psi", "u", "v", "w", "r"), 0.0)
    frames = proto.state_frames(nav)
    for k, t in enumerate(TIMES):
        frames.append(proto.sync_frame(k, t))
    frames.append(proto.heartbeat_frame("plant", PLANT_POWEROFF, 0, 0.3))

    def is_boot(frame: Frame) -> bool:
        d = proto.decode(frame)
        return d is not None and proto.heartbeat_state(d, "controller") == CTRL_BOOT
    return ep, frames, is_boot


@pytest.mark.parametrize("make", [_mavlink, _can], ids=["mavlink", "can"])
def test_one_serve_loop_for_both_transports(make) -> None:
    ep, frames, is_boot = make()
    ep.link.close()
    ep.link = link = ScriptedLink(frames)
    asked: list[float] = []

    def step(t: float, signals: dict[str, float]) -> tuple[dict[str, float], dict]:
        asked.append(t)
        return {}, {"solve_ms": 0.0}

    assert ep.serve(step) == 0
    assert asked == pytest.approx([0.1, 0.2], abs=1e-6)
    assert ep.samples_answered == 2 and ep.duplicates == 3 and ep.poweroff
    assert is_boot(link.sent[0])  # announced itself before the first sample


class _FdLink(ScriptedLink):
    """A scripted link that can tell whether a frame waits: its `fileno` is a pipe's read
    end, readable while `waiting` says so."""

    def __init__(self, frames: list[Frame], waiting: Callable[[], bool]) -> None:
        super().__init__(frames)
        self._r, self._w = os.pipe()
        self._waiting = waiting

    def fileno(self) -> int:
        os.set_blocking(self._r, False)
        try:
            os.read(self._r, 16)
        except BlockingIOError:
            pass
        if self._waiting():
            os.write(self._w, b"x")
        return self._r

    def _close(self) -> None:
        os.close(self._r)
        os.close(self._w)


@pytest.mark.parametrize("busy_at", [None, 0.2])
def test_prepare_runs_after_the_answer_only_when_no_frame_waits(busy_at) -> None:
    """A step's `prepare` runs once after each answer, after the answer is on the link, and
    not when a frame is already waiting (there the next sample goes first)."""
    ep, frames, _ = _mavlink()
    ep.link.close()
    answered: list[float] = []
    link = _FdLink(frames, lambda: busy_at is not None and bool(answered)
                   and abs(answered[-1] - busy_at) < 1e-6)
    ep.link = link
    events: list[tuple[str, float, int]] = []

    class Step:
        def __call__(self, t: float, signals: dict[str, float]) -> tuple[dict, dict]:
            answered.append(t)
            events.append(("step", t, len(link.sent)))
            return {}, {"solve_ms": 0.0}

        def prepare(self) -> None:
            events.append(("prepare", answered[-1], len(link.sent)))

    assert ep.serve(Step()) == 0
    steps = [e for e in events if e[0] == "step"]
    prepared = [e for e in events if e[0] == "prepare"]
    assert [round(e[1], 6) for e in steps] == [0.1, 0.2]
    want = [0.1, 0.2] if busy_at is None else [0.1]
    assert [round(e[1], 6) for e in prepared] == want
    for step_ev, prep_ev in zip(steps, prepared, strict=False):
        assert prep_ev[2] > step_ev[2]  # the answer's frames went out before it


@pytest.mark.parametrize("by_testbench", [False, True], ids=["by_hand", "by_testbench"])
def test_boot_is_said_once_by_a_controller_the_testbench_started(
        by_testbench: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    """Over real loopback UDP, a plant that sends no sample for 0.9 s: a controller started
    by hand keeps saying BOOT (the plant may not be listening yet); one with the testbench's
    lifeline says it once (the plant's socket was open first), so a lockstep log's frames
    and their sequence numbers do not depend on how long the plant took to start."""
    plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plant.bind(("127.0.0.1", 0))
    read_end, write_end = os.pipe()
    try:
        if by_testbench:
            monkeypatch.setenv(LIFELINE_ENV, str(read_end))
        else:
            monkeypatch.delenv(LIFELINE_ENV, raising=False)
        ep = ControllerEndpoint(f"udp:127.0.0.1:{plant.getsockname()[1]}", HOVERCRAFT)
        assert ep.next_sample(0.9) is None  # no sample: it waited the whole timeout
        ep.link.close()
        codec = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)
        plant.setblocking(False)
        boots = []
        while True:
            try:
                data = plant.recv(2048)
            except BlockingIOError:
                break
            boots += [m.get_seq()
                      for m in codec.decode(Frame(data))
                      if m.get_type() == "HEARTBEAT"
                      and m.system_status == mc.mav.MAV_STATE_BOOT]
    finally:
        plant.close()
        os.close(read_end)
        os.close(write_end)
    if by_testbench:
        assert boots == [0]
    else:
        assert len(boots) >= 2 and boots == list(range(len(boots)))
