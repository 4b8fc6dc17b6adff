"""The lockstep plant's batched frames leave even when the loop stops waiting for answers
(an outage longer than `response_timeout`, a killed controller under a failsafe): a poll
flushes, so no frame waits past the step it was sent in. Whole runs of the shipped ROV
docking scenario (FMU, controller process, host-local CAN bus), 4 s of sim time."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.transports.can.link import CanLink
from testbench.log.reader import read_log
from testbench.running.run import run_scenario
from testbench.scenario.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
FAILSAFE = '[failsafe]\ntimeout = 0.3\naction = "hold"\n\n'


def _scenario(tmp_path: Path, extra: str, duration: float = 4.0) -> Path:
    text = (ROOT / "scenarios" / "rov" / "rov_docking_bsc.toml").read_text()
    text = text.replace('"../../fmus', f'"{ROOT}/fmus').replace("duration = 60.0",
                                                               f"duration = {duration}")
    text = text.replace("period = 0.01\n", "period = 0.01\nresponse_timeout = 0.5\n")
    assert "response_timeout = 0.5" in text
    path = tmp_path / "scenario.toml"
    path.write_text(text.replace("[criteria]", extra + FAILSAFE + "[criteria]"))
    return path


@pytest.fixture
def held(monkeypatch: pytest.MonkeyPatch) -> dict:
    """Watches the plant's CanLink (the only one in this process): `stale` lists the sim
    times of frames still batched when a later step sent again, `at_close` what was batched
    when it closed (the POWEROFF, sent after the last step, leaves at close; instrumentation
    around the real link, which still does the sending)."""
    seen: dict = {"stale": [], "at_close": None, "times": []}
    send_local, close = CanLink._send_local, CanLink._close

    def watched_send(self: CanLink, packed: bytes) -> None:
        now = self.clock()
        if not self._out:
            seen["times"] = []
        seen["stale"].extend(t for t in seen["times"] if t < now)
        send_local(self, packed)
        if self._out:
            seen["times"].append(now)

    def watched_close(self: CanLink) -> None:
        seen["at_close"] = len(self._out)
        close(self)

    monkeypatch.setattr(CanLink, "_send_local", watched_send)
    monkeypatch.setattr(CanLink, "_close", watched_close)
    return seen


def _commands_after(log: Path, t: float) -> int:
    return sum(1 for m in read_log(log, ["/link/can0/to_plant"])
               if m.data["msg_type"] == "THR1_CMD" and m.data.get("fate") == "delivered"
               and m.log_time_s > t)


def test_commands_come_back_after_an_outage_longer_than_the_response_timeout(
        tmp_path: Path, held: dict) -> None:
    """to_plant cut for 1 s (response timeout 0.5 s): the loop stalls and stops waiting;
    its frames still reach the controller, whose commands come back after the outage (with
    the frames held until close: 50 commands, all before it). How many come back is the
    wall clock's: the stalled loop runs free until the first answer arrives (4 s runs:
    60-300 of 400 at loads 7-12)."""
    extra = "[link.impair.to_plant]\noutages = [[0.5, 1.5]]\n\n"
    out = tmp_path / "out"
    scenario = load_scenario(_scenario(tmp_path, extra, duration=6.0))
    r = run_scenario(scenario, out, say=lambda *_: None).result
    assert r["samples"] == 600 and r["metrics"]["controller"]["stalls"] == 1
    assert r["commands"] > 50 and _commands_after(out / "log.mcap", 1.5) > 0, r["reasons"]
    assert held["stale"] == [] and held["at_close"] <= 1


def test_a_killed_controller_under_a_failsafe_leaves_nothing_batched(
        tmp_path: Path, held: dict) -> None:
    """Killed at 0.5 s, failsafe hold: the plant keeps stepping and sending (nobody reads);
    every step's frames leave within that step (held until close: 16,556 frames, 3 MB)."""
    extra = '[[controller_faults]]\nkind = "kill"\nt = 0.5\n\n'
    r = run_scenario(load_scenario(_scenario(tmp_path, extra)), tmp_path / "out",
                     say=lambda *_: None).result
    assert r["steps"] == 800 and r["metrics"]["controller"]["deaths"] == 1, r["reasons"]
    assert held["stale"] == [] and held["at_close"] <= 1
