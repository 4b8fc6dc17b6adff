"""A small pymavlink ground station for the tests: HEARTBEATs as MAV_TYPE_GCS (255/190),
requests to the plant, and every message it is sent, kept by type."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mav


class GroundStation:
    def __init__(self, port: int, system: int = 255, component: int = 190,
                 key: bytes | None = None) -> None:
        """`key`: sign what it sends and take only validly signed frames (MAVLink 2)."""
        self.to = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.me = mav.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = mav.MAVLink(None)
        if key is not None:
            self.me.signing.secret_key, self.me.signing.sign_outgoing = key, True
            self.me.signing.timestamp = int((time.time() - 1420070400) * 100_000)
            self.parser.signing.secret_key = key
        self.got: list = []
        self._beat = 0.0

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.me), self.to)

    def pump(self) -> None:
        """Read what arrived; a HEARTBEAT every 0.5 s (wall) keeps the plant sending."""
        if time.monotonic() - self._beat >= 0.5:
            self._beat = time.monotonic()
            self.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID,
                                                    0, 0, mav.MAV_STATE_ACTIVE, 3))
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, ConnectionRefusedError):
                return
            try:
                self.got += [m for m in self.parser.parse_buffer(data) or []
                             if m.get_type() != "BAD_DATA"]
            except mav.MAVError:
                pass

    def wait(self, pred: Callable, timeout: float = 60.0, after: int = 0):
        """The first message since index `after` for which `pred` holds (polling)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump()
            for m in self.got[after:]:
                if pred(m):
                    return m
            time.sleep(0.01)
        kinds = sorted({m.get_type() for m in self.got})
        raise AssertionError(f"not received within {timeout} s; got {kinds}")

    def command(self, cmd: int, *params: float, use_int: bool = False, target: int = 1):
        """COMMAND_LONG (or COMMAND_INT) to the plant; its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        n = len(self.got)
        if use_int:
            self.send(mav.MAVLink_command_int_message(1, target, 0, cmd, 0, 0, *p[:4],
                                                      int(p[4]), int(p[5]), p[6]))
        else:
            self.send(mav.MAVLink_command_long_message(1, target, cmd, 0, *p))
        return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
                         after=n)

    def close(self) -> None:
        self.sock.close()
