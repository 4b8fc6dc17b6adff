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


SIGBLK_CONTROLLER = '''import sys
with open("/proc/self/status") as f:
    print(*[ln.strip() for ln in f if ln.startswith("SigBlk")], file=sys.stderr, flush=True)
from hil.transports.mavlink.endpoint import ControllerEndpoint
args = dict(zip(sys.argv[1::2], sys.argv[2::2]))
ControllerEndpoint(args["--link"], args["--binding"]).serve(
    lambda t, signals: ({"tau_u": 0.2, "tau_r": 0.05}, {}))
'''


def test_an_early_controller_has_no_signal_blocked(crash_scenario, tmp_path):
    """The plant worker blocks SIGINT and SIGTERM until its run takes them over; a
    controller started before that must not inherit the mask (found in review: it then
    ignored the SIGTERM of `stop()`)."""
    controller = tmp_path / "sigblk.py"
    controller.write_text(SIGBLK_CONTROLLER)
    path = crash_scenario("none", duration=1.0)
    path.write_text(path.read_text().replace(str(tmp_path / "controller.py"), str(controller)))
    assert str(controller) in path.read_text()
    out = tmp_path / "run"
    result = run_supervised(load_scenario(path), out, say=_quiet, handle_signals=True).result
    assert result["verdict"] == "pass"
    masks = [ln for ln in (out / "controller.log").read_text().splitlines()
             if ln.startswith("SigBlk")]
    assert masks == ["SigBlk:\t0000000000000000"]


def test_a_controller_that_cannot_start_and_a_config_error_leave_nothing(crash_scenario,
                                                                        tmp_path):
    """An early start whose controller command does not exist, then a configuration error
    found in the worker: the error is the one said, and no folder or log is left (found in
    review: the empty controller.log kept its folders)."""
    from hil.errors import ConfigError

    path = crash_scenario("none")
    text = path.read_text().replace("crash_kind = 0", "crash_kind = 0, no_such_parameter = 1")
    path.write_text(text.replace(f'"{{python}}", "{tmp_path / "controller.py"}"',
                                 f'"{tmp_path / "no-such-controller"}"'))
    assert "no-such-controller" in path.read_text()
    out = tmp_path / "deep" / "bad"
    try:
        run_supervised(load_scenario(path), out, say=_quiet)
    except ConfigError as exc:
        assert "no_such_parameter" in str(exc)
    else:
        raise AssertionError("the configuration error was not raised")
    assert not (tmp_path / "deep").exists()
