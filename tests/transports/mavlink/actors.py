"""Other processes on a MAVLink link, for the peer and signing tests; each prints one JSON
line of what it did and saw.

- `gcs`: a ground station beside the controller: HEARTBEAT (MAV_TYPE_GCS, 255/190) at 2 Hz to
  the plant, counts the ODOMETRY it is sent, until the plant's POWEROFF or `--seconds`.
- `spoof-plant`: announces itself as a ground station, and once ODOMETRY flows answers each
  sample with a HIL_ACTUATOR_CONTROLS claiming the controller's identity (1/191), controls all
  0.777, `--count` times; every 10th answer also a HEARTBEAT claiming to be the controller
  (a takeover attempt). With `--blind` it announces nothing and guesses sample times k * 0.1.
- `spoof-controller`: forged plant frames (1/1) to a controller's port: ODOMETRY at
  t = 1000 s and a POWEROFF HEARTBEAT, `--count` of each over `--seconds`.
"""

from __future__ import annotations

import argparse
import json
import socket
import time

from pymavlink.dialects.v20 import common as mav

SPOOF = 0.777


def _sock(target: str) -> tuple[socket.socket, tuple[str, int]]:
    """A UDP socket for `udp:HOST:PORT`, or a TCP connection for `tcp:HOST:PORT`."""
    kind, _, rest = target.partition(":")
    host, _, port = rest.rpartition(":")
    if kind == "tcp":
        s = socket.create_connection((host, int(port)), timeout=10.0)
        s.setblocking(False)
        return s, (host, int(port))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s, (host, int(port))


def _recv(s: socket.socket, parser: mav.MAVLink) -> list:
    out = []
    while True:
        try:
            data, _ = s.recvfrom(65536)
        except (BlockingIOError, ConnectionRefusedError):
            return out
        if not data and s.type == socket.SOCK_STREAM:
            return out
        try:
            out += parser.parse_buffer(data) or []
        except mav.MAVError:
            pass


def _send(s: socket.socket, to: tuple[str, int], data: bytes) -> None:
    try:
        if s.type == socket.SOCK_STREAM:
            s.sendall(data)
        else:
            s.sendto(data, to)
    except OSError:
        pass


def gcs(target: str, seconds: float) -> dict:
    s, to = _sock(target)
    me = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    parser = mav.MAVLink(None)
    seen = {"odometry": 0, "plant_heartbeats": 0, "poweroff": False, "heartbeats_sent": 0}
    last, end = 0.0, time.monotonic() + seconds
    while time.monotonic() < end and not seen["poweroff"]:
        if time.monotonic() - last >= 0.5:
            _send(s, to, mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID,
                                                       0, 0, mav.MAV_STATE_ACTIVE, 3).pack(me))
            seen["heartbeats_sent"] += 1
            last = time.monotonic()
        for m in _recv(s, parser):
            if m.get_type() == "ODOMETRY":
                seen["odometry"] += 1
            elif m.get_type() == "HEARTBEAT":
                seen["plant_heartbeats"] += 1
                seen["poweroff"] |= m.system_status == mav.MAV_STATE_POWEROFF
        time.sleep(0.005)
    return seen


def spoof_plant(target: str, count: int, blind: bool, seconds: float, key: str = "") -> dict:
    s, to = _sock(target)
    me = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    fake = mav.MAVLink(None, srcSystem=1, srcComponent=191)  # the controller's identity
    if key:  # signed, with a key of its own
        fake.signing.secret_key = open(key, "rb").read()
        fake.signing.sign_outgoing = True
        fake.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    parser = mav.MAVLink(None)
    done = {"commands": 0, "takeover_heartbeats": 0, "announcements": 0}
    controls = [SPOOF] * 16
    k, last, end = 0, 0.0, time.monotonic() + seconds
    while done["commands"] < count and time.monotonic() < end:
        times = []
        if blind:
            times, k = [k * 100_000], k + 1
            time.sleep(0.01)
        else:
            if time.monotonic() - last >= 0.5:
                _send(s, to, mav.MAVLink_heartbeat_message(
                    mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE,
                    3).pack(me))
                done["announcements"] += 1
                last = time.monotonic()
            times = [m.time_usec for m in _recv(s, parser) if m.get_type() == "ODOMETRY"]
            time.sleep(0.002)
        for usec in times:
            if done["commands"] >= count:
                break
            _send(s, to, mav.MAVLink_hil_actuator_controls_message(
                usec, controls, mav.MAV_MODE_FLAG_HIL_ENABLED, 0).pack(fake))
            done["commands"] += 1
            if done["commands"] % 10 == 0:
                _send(s, to, mav.MAVLink_heartbeat_message(
                    mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                    mav.MAV_STATE_ACTIVE, 3).pack(fake))
                done["takeover_heartbeats"] += 1
    return done


def spoof_controller(target: str, count: int, seconds: float) -> dict:
    s, to = _sock(target)
    plant = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    nan = [float("nan")] + [0.0] * 20
    done = {"odometry": 0, "poweroff": 0}
    for i in range(count):
        _send(s, to, mav.MAVLink_odometry_message(
            1_000_000_000 + i, mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD, 0, 0, 0,
            [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, nan, nan, 0, mav.MAV_ESTIMATOR_TYPE_NAIVE,
            100).pack(plant))
        done["odometry"] += 1
        _send(s, to, mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_GENERIC, 0, 0, mav.MAV_STATE_POWEROFF,
            3).pack(plant))
        done["poweroff"] += 1
        time.sleep(seconds / count)
    return done


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=("gcs", "spoof-plant", "spoof-controller"))
    ap.add_argument("--target", required=True, help="udp:HOST:PORT or tcp:HOST:PORT")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--count", type=int, default=100)
    ap.add_argument("--blind", action="store_true")
    ap.add_argument("--key", default="", help="sign with this key file")
    a = ap.parse_args()
    if a.mode == "gcs":
        out = gcs(a.target, a.seconds)
    elif a.mode == "spoof-plant":
        out = spoof_plant(a.target, a.count, a.blind, a.seconds, a.key)
    else:
        out = spoof_controller(a.target, a.count, a.seconds)
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
