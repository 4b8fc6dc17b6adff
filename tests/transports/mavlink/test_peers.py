"""Who may talk on a MAVLink run, with real processes on loopback: a ground station watches
beside the controller, a spoofer's commands reach no actuator, a forged ODOMETRY or POWEROFF
does not move the controller, and a controller restarted by hand is learned again."""

from __future__ import annotations

import base64
import json
import signal
import subprocess
import sys
import time

from hil.binding import load_binding
from testbench.log.reader import read_log
from tests.transports.mavlink.actors import SPOOF
from tests.transports.mavlink.conftest import (
    BINDING,
    ROOT,
    Bench,
    actor,
    actor_result,
    controller,
    free_port,
    udp_port_of,
)

SECONDS = 8.0


def _external(scenario, tmp_path, port: int, clock: str = "realtime", duration=SECONDS,
              append: str = "") -> tuple[Bench, str]:
    # these tests are about who may talk, not timing: a loaded 2-core machine misses a
    # realtime step's deadline now and then (0.35-0.67 of them at load 10-12), which is
    # the timing criteria's business, so they do not decide the verdict here
    path = scenario({'clock = "lockstep"': f'clock = "{clock}"',
                     "duration = 60.0": f"duration = {duration}",
                     'address = "udp:127.0.0.1:0"': f'address = "udp:127.0.0.1:{port}"',
                     "max_deadline_miss_ratio = 0.05": "max_deadline_miss_ratio = 1.0"},
                    append)
    bench = Bench(str(path), "--out", str(tmp_path / "run"), "--external")
    bench.wait_for("waiting for an external controller")
    return bench, f"udp:127.0.0.1:{port}"


def _result(tmp_path) -> dict:
    return json.loads((tmp_path / "run" / "result.json").read_text())


def _spoofed_values() -> set[float]:
    return {round(s.to_physical(SPOOF), 9) for s in load_binding(BINDING).actuators.values()}


def test_a_ground_station_watches_and_a_spoofer_is_ignored(scenario, tmp_path):
    bench, link = _external(scenario, tmp_path, free_port())
    gcs = actor("gcs", "--target", link, "--seconds", "150")
    spoofer = actor("spoof-plant", "--target", link, "--count", "60", "--seconds", "150")
    time.sleep(1.5)  # their HEARTBEATs arrive first: neither may start the run
    ctrl = controller(link)
    out = bench.finish()
    _, err = ctrl.communicate(timeout=60)
    assert ctrl.returncode == 0, err
    seen, spoofed = actor_result(gcs), actor_result(spoofer)
    r = _result(tmp_path)
    assert r["verdict"] == "pass", (r["reasons"], out)
    assert spoofed["commands"] == 60  # it saw samples and answered 60 of them
    peers = r["transport"]["peers"]
    assert peers["controller"]["relearned"] == 0
    assert peers["controller"]["address"] not in peers["watchers"]
    assert len(peers["watchers"]) == 2  # the ground station and the spoofer
    assert {w["type"] for w in peers["watchers"].values()} == {6}  # MAV_TYPE_GCS
    assert peers["ignored_commands"] == 60
    assert peers["foreign"] == 60 + spoofed["takeover_heartbeats"]
    # the ground station got the stream: samples and the plant's heartbeats, and POWEROFF
    assert seen["odometry"] >= 0.5 * r["samples"] and seen["plant_heartbeats"] >= 3
    assert seen["poweroff"]
    # not one spoofed command was applied; every refused frame is in the log
    log = tmp_path / "run" / "log.mcap"
    applied = {round(v, 9) for m in read_log(log, ["/plant/inputs"])
               for v in m.data["signals"].values()}
    assert not applied & _spoofed_values()
    refused = [m.data for m in read_log(log, ["/link/mav0/to_plant"])
               if m.data["fate"] == "rejected"]
    assert len(refused) == peers["foreign"]
    assert all(d["reason"].startswith("foreign: ") for d in refused)


def test_a_blind_spoofer_is_foreign_and_counted(scenario, tmp_path):
    bench, link = _external(scenario, tmp_path, free_port())
    ctrl = controller(link)
    time.sleep(0.5)
    spoofer = actor("spoof-plant", "--blind", "--target", link, "--count", "150")
    spoofed = actor_result(spoofer)
    out = bench.finish()
    ctrl.communicate(timeout=60)
    r = _result(tmp_path)
    assert r["verdict"] == "pass", (r["reasons"], out)
    peers = r["transport"]["peers"]
    assert peers["ignored_commands"] == 0 and peers["watchers"] == {}
    assert peers["foreign"] == spoofed["commands"] + spoofed["takeover_heartbeats"]
    assert r["commands"] == r["samples"]


def test_the_controller_refuses_forged_plant_frames(scenario, tmp_path):
    bench, link = _external(scenario, tmp_path, free_port())
    ctrl = controller(link)
    port = udp_port_of(ctrl.pid)
    forger = actor("spoof-controller", "--target", f"udp:127.0.0.1:{port}", "--count", "40",
                   "--seconds", "4")
    forged = actor_result(forger)
    out = bench.finish()
    _, err = ctrl.communicate(timeout=60)
    assert ctrl.returncode == 0, err  # it stopped on the plant's POWEROFF, not a forged one
    r = _result(tmp_path)
    assert r["verdict"] == "pass", (r["reasons"], out)
    assert forged == {"odometry": 40, "poweroff": 40}
    assert r["commands"] >= r["samples"] - 2  # the forged t = 1000 s sample blinded nothing
    assert "refused frames not from the plant" in err and "foreign 80" in err


def test_a_controller_restarted_by_hand_is_learned_again(scenario, tmp_path):
    failsafe = ('\n[failsafe]\ntimeout = 0.3\naction = "command"\n'
                'command = { tau_u = 0.0, tau_r = 0.0 }\n')
    bench, link = _external(scenario, tmp_path, free_port(), duration=16.0, append=failsafe)
    first = controller(link)
    udp_port_of(first.pid)
    time.sleep(5.0)  # it has been answering for a while
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=10)
    second = controller(link)
    bench.finish()
    _, err = second.communicate(timeout=60)
    assert second.returncode == 0, err
    r = _result(tmp_path)
    peers = r["transport"]["peers"]
    assert peers["controller"]["relearned"] == 1
    events = [m.data for m in read_log(tmp_path / "run" / "log.mcap", ["/events"])]
    relearned = [e for e in events if e["kind"] == "controller_relearned"]
    assert len(relearned) == 1
    t_relearn = relearned[0]["t"]
    inputs = [m.data for m in read_log(tmp_path / "run" / "log.mcap", ["/plant/inputs"])
              if m.data["source"] == "controller"]
    assert any(d["t"] > t_relearn + 1.0 for d in inputs)  # the loop went on with the new one
    assert r["failsafe"]["activations"] >= 1  # the gap
    assert r["metrics"]["timing"]["deadline_misses"] >= 3


def _run(path, out):
    return subprocess.run([sys.executable, "-m", "testbench.cli", "run", str(path), "--out",
                           str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)


IDENTITY = '''
[link.identity]
controller = { system = 7, component = 42, type = "onboard_controller" }
plant = { system = 3, component = 1 }
'''


def test_identities_from_the_scenario_reach_both_ends(scenario, tmp_path):
    path = scenario({"duration = 60.0": "duration = 5.0"}, IDENTITY)
    done = _run(path, tmp_path / "run")
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    assert done.returncode == 0 and r["verdict"] == "pass", (r["reasons"], done.stdout)
    c = r["transport"]["peers"]["controller"]
    assert (c["system"], c["component"], c["type"]) == (7, 42, 18)
    log = tmp_path / "run" / "log.mcap"
    started = [m.data for m in read_log(log, ["/events"]) if m.data["kind"] ==
               "controller_started"][0]
    link = started["details"]["argv"][started["details"]["argv"].index("--link") + 1]
    assert link.endswith("?system=7&component=42&plant_system=3")
    plant = [base64.b64decode(m.data["raw"]) for m in read_log(log, ["/link/mav0/to_controller"])]
    ctl = [base64.b64decode(m.data["raw"]) for m in read_log(log, ["/link/mav0/to_plant"])]
    assert {(b[5], b[6]) for b in plant} == {(3, 1)} and {(b[5], b[6]) for b in ctl} == {(7, 42)}


def test_bad_identities_are_refused_before_anything_starts(scenario, tmp_path):
    bad = '''
[link.identity]
controller = { system = 300, component = 191, type = "submarine_boat" }
plant = { system = 1, componnt = 1 }
other = 1
'''
    done = _run(scenario({}, bad), tmp_path / "never")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    for text in ("link.identity.controller.system = 300", "an integer 1..255",
                 "link.identity.controller.type = 'submarine_boat'", "a MAV_TYPE by name",
                 "link.identity.plant.componnt", "link.identity.other"):
        assert text in done.stderr, done.stderr
    assert not (tmp_path / "never").exists()
