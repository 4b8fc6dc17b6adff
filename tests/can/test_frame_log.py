"""The per-frame fast paths write and pack exactly what python-can would: the candump line
of `FrameLog.write_frame` and the datagram of `HostLocalMulticastBus.pack`."""

from __future__ import annotations

import random
from pathlib import Path

import can
import msgpack
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from hil.transports.can.frame_log import FrameLog
from hil.transports.can.local_bus import HostLocalMulticastBus, _plain

IDS = (0, 1, 0x7F, 0x80, 0xFF, 0x100, 0x7FF, 0x800, 0xFFFF, 0x10000, 0x1FFFFFFF)


def _frames(n: int, seed: int) -> list[tuple[float, int, bytes, bool, str]]:
    rnd = random.Random(seed)
    t = 0.0
    out = []
    for _ in range(n):
        t += rnd.choice((0.0, 0.001, 0.25, -0.5))  # repeats and a clock going back
        can_id = rnd.choice(IDS + (rnd.randrange(0x800), rnd.randrange(0x20000000)))
        data = bytes(rnd.randrange(256) for _ in range(rnd.randrange(9)))
        out.append((t, can_id, data, rnd.random() < 0.5, rnd.choice(("can0", "vcan0", "3"))))
    return out


@pytest.mark.parametrize("start", [0.0, 12.5])
def test_candump_lines_are_python_cans(tmp_path: Path, start: float) -> None:
    frames = [(t + start, *rest) for t, *rest in _frames(2000, seed=7)]
    fast, ref = FrameLog([tmp_path / "fast.log"]), can.Logger(tmp_path / "ref.log")
    for t, can_id, data, is_rx, channel in frames:
        fast.write_frame(t, can_id, data, is_rx, channel)
        ref.on_message_received(can.Message(timestamp=t, arbitration_id=can_id, data=data,
                                            is_extended_id=can_id > 0x7FF, is_rx=is_rx,
                                            channel=channel))
    fast.close()
    ref.stop()
    text = (tmp_path / "fast.log").read_text()
    assert text == (tmp_path / "ref.log").read_text()
    assert text.count("\n") == len(frames)


def test_other_formats_get_a_message(tmp_path: Path) -> None:
    log = FrameLog([tmp_path / "f.log", tmp_path / "f.asc"])
    log.write_frame(1.5, 0x101, b"\x01\x02", True, "can0")
    log.close()
    assert "101#0102 R" in (tmp_path / "f.log").read_text()
    assert "101" in (tmp_path / "f.asc").read_text()


def test_packed_datagram_is_python_cans() -> None:
    bus = HostLocalMulticastBus.__new__(HostLocalMulticastBus)  # no socket: pack only
    bus._heads = {}
    for _, can_id, data, _, channel in _frames(3000, seed=11):
        tag = channel + ".b" * (can_id % 3) + "x" * (can_id % 40)
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=can_id > 0x7FF,
                          is_fd=False, channel=tag)
        assert bus.pack(can_id, data, tag) == pack_message(msg)


def test_only_a_plain_classic_frame_skips_the_message_checks() -> None:
    def item(**kw: object) -> dict:
        msg = can.Message(arbitration_id=0x101, data=b"\x01" * 8, is_extended_id=False,
                          channel="n1")
        return {**msgpack.unpackb(pack_message(msg), raw=False), **kw}

    assert _plain(item()) == (0x101, b"\x01" * 8, "n1")
    for odd in ({"is_remote_frame": True}, {"is_error_frame": True}, {"is_fd": True},
                {"is_extended_id": True}, {"arbitration_id": 0x800}, {"dlc": 7},
                {"data": b"\x00" * 9, "dlc": 9}, {"channel": 5}, {"arbitration_id": -1},
                {"bitrate_switch": True}, {"extra": 1}):
        assert _plain(item(**odd)) is None, odd
    assert _plain([1, 2]) is None
