"""The plant worker's early controller start (`EarlyStart`, `running/controller_process.py`):
when it applies, that the controller says BOOT only once released, that a run stopped by a
configuration error leaves no folder, log or process behind, and that a folder holding a
previous run (--force) is still run the old way."""

from __future__ import annotations

import json
import os

from hil.transports.mavlink import codec as mc
from testbench.running.controller_process import EarlyStart
from testbench.running.supervisor import run_supervised
from testbench.scenario.schema import load_scenario

from .test_crash import running, wait_gone


def _quiet(*_: object) -> None:
    pass


def _boots(link, timeout: float) -> list[str]:
    """The message types of the frames arriving within `timeout`."""
    frame = link.recv(timeout)
    if frame is None:
        return []
    return [m.get_type() for m in mc.MavlinkCodec(mc.PLANT_SYSTEM,
                                                   mc.PLANT_COMPONENT).decode(frame)]


def test_an_early_controller_says_boot_only_once_released(crash_scenario, tmp_path):
    scenario = load_scenario(crash_scenario("none"))
    early = EarlyStart.begin(scenario, tmp_path / "run")
    assert early is not None
    try:
        assert early.address.startswith("udp:127.0.0.1:")
        assert early.process.log_path == tmp_path / "run" / "controller.log"
        # the controller starts, builds and waits: nothing on the link while gated
        assert _boots(early.link, 2.0) == []
        assert early.process.alive()
        early.process.release()
        assert "HEARTBEAT" in _boots(early.link, 30.0)
    finally:
        pid = early.process.pid
        early.discard()
    assert wait_gone([pid], timeout=5.0) == []
    assert not (tmp_path / "run").exists()  # made for it, removed with it


def test_no_early_start_where_a_previous_run_must_be_cleared_first(crash_scenario,
                                                                  tmp_path):
    scenario = load_scenario(crash_scenario("none", duration=1.0))
    out = tmp_path / "run"
    out.mkdir()
    (out / "result.json").write_text("{}")
    (out / "controller.log").write_text("the previous run's\n")
    assert EarlyStart.begin(scenario, out) is None
    result = run_supervised(scenario, out, say=_quiet, clear_previous=True).result
    assert result["verdict"] == "pass"
    assert "the previous run's" not in (out / "controller.log").read_text()
    assert json.loads((out / "result.json").read_text())["verdict"] == "pass"


def test_an_existing_empty_folder_gets_the_early_start_and_keeps_a_users_file(
        crash_scenario, tmp_path):
    scenario = load_scenario(crash_scenario("none", duration=1.0))
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    result = run_supervised(scenario, out, say=_quiet, clear_previous=True).result
    assert result["verdict"] == "pass" and result["commands"] > 0
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "controller.log").is_file()


def test_a_config_error_after_the_early_start_leaves_nothing_behind(crash_scenario,
                                                                   tmp_path):
    from hil.errors import ConfigError

    path = crash_scenario("none")  # an FMU parameter the binding lacks: found in the worker
    path.write_text(path.read_text().replace("crash_kind = 0",
                                             "crash_kind = 0, no_such_parameter = 1"))
    scenario = load_scenario(path)
    before = set(os.listdir("/proc"))
    out = tmp_path / "deep" / "bad"
    try:
        run_supervised(scenario, out, say=_quiet)
    except ConfigError as exc:
        assert "no_such_parameter" in str(exc)
    else:
        raise AssertionError("the configuration error was not raised")
    assert not (tmp_path / "deep").exists()
    new = [int(p) for p in set(os.listdir("/proc")) - before if p.isdigit()]
    controllers = [p for p in new if running(p) and _cmdline(p).endswith("controller.py")]
    assert controllers == []


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""
