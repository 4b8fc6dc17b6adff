"""The CAN transport's frame files from a run's log: Vector `.asc` and `.blf`, through
python-can's own writers (what `can.LogReader`, CANalyzer and asammdf read).

The same view as the frame logs a run writes as it goes (`frame_log.py`): the plant's, so a
frame to the plant is received (Rx) and one to the controller transmitted (Tx), on the channel
named after the link; times are absolute, so a file starts at the run's start.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import can

from hil.transports.export import ExportFrame, Writer

STANDARD_ID_MAX = 0x7FF


def _write(writer: can.io.generic.MessageWriter, frames: Iterable[ExportFrame]) -> int:
    n = 0
    try:
        for fr in frames:
            writer.on_message_received(can.Message(
                timestamp=fr.time_ns / 1e9, arbitration_id=fr.msg_id, data=fr.raw,
                is_extended_id=fr.msg_id > STANDARD_ID_MAX, is_rx=fr.direction == "to_plant",
                channel=fr.link))
            n += 1
    finally:
        writer.stop()
    return n


def write_asc(frames: Iterable[ExportFrame], path: Path) -> int:
    return _write(can.ASCWriter(path), frames)


def write_blf(frames: Iterable[ExportFrame], path: Path) -> int:
    return _write(can.BLFWriter(path), frames)


FORMATS: dict[str, Writer] = {"asc": write_asc, "blf": write_blf}
