"""The MAVLink transport's frame file: `.tlog`, as MAVProxy and QGroundControl write it.

Each frame is preceded by its time as an 8-byte big-endian count of microseconds since the
Unix epoch, then the frame's bytes as they crossed the link; pymavlink's
`mavutil.mavlink_connection("x.tlog")`, mavlogdump.py and MAVExplorer read it. No parsing is
needed to write it, so this module imports no pymavlink.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from pathlib import Path

from hil.transports.export import ExportFrame, Writer

_STAMP = struct.Struct(">Q")


def write_tlog(frames: Iterable[ExportFrame], path: Path) -> int:
    n = 0
    with open(path, "wb") as f:
        for fr in frames:
            f.write(_STAMP.pack(max(0, fr.time_ns // 1000)))
            f.write(fr.raw)
            n += 1
    return n


FORMATS: dict[str, Writer] = {"tlog": write_tlog}
