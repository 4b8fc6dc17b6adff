"""MAVLink on a byte stream (TCP, serial): frame boundaries from the bytes themselves.

Why a framer of our own: a datagram is one frame, a stream is not; the impairment layer and
the log work on whole frames, so a stream link cuts its bytes into frames before anything
else sees them. A frame starts at a MAVLink 1 (0xFE) or 2 (0xFD) marker; its length comes
from the header (13 more bytes when signed); its CRC (with the message's CRC_EXTRA) must
hold, else the marker was noise and the search goes on one byte later (how a receiver
finds its way again after a damaged frame). A frame with an incompatibility flag other than
signing, or with a message id this dialect does not know (no CRC_EXTRA to prove it), is not
taken: a stray marker byte must not swallow the frames behind it.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mav
from pymavlink.generator.mavcrc import x25crc

MARKERS = (0xFD, 0xFE)
MAX_BUFFER = 1 << 16  # bytes kept waiting for the rest of a frame


def _crc_ok(frame: bytes, msg_id: int, body_end: int) -> bool:
    cls = mav.mavlink_map.get(msg_id)
    if cls is None:
        return False  # unknown id: nothing proves these bytes are a frame
    crc = x25crc(frame[1:body_end])
    crc.accumulate(bytes([cls.crc_extra]))
    return crc.crc == int.from_bytes(frame[body_end:body_end + 2], "little")


class Framer:
    """Bytes in, whole frames out; `skipped` counts bytes that were no frame."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.skipped = 0

    def feed(self, data: bytes) -> list[bytes]:
        buf = self._buf
        buf += data
        out: list[bytes] = []
        while buf:
            start = next((i for i, b in enumerate(buf) if b in MARKERS), len(buf))
            if start:
                self.skipped += start
                del buf[:start]
                continue
            if buf[0] == 0xFD:
                if len(buf) < 10:
                    break
                if buf[2] & ~0x01:  # an incompatibility flag no MAVLink 2 peer sets
                    self.skipped += 1
                    del buf[:1]
                    continue
                body_end = 10 + buf[1]
                total = body_end + 2 + (13 if buf[2] & 0x01 else 0)
                msg_id = int.from_bytes(buf[7:10], "little")
            else:
                if len(buf) < 6:
                    break
                body_end = 6 + buf[1]
                total, msg_id = body_end + 2, buf[5]
            if len(buf) < total:
                if len(buf) > MAX_BUFFER:
                    self.skipped += 1
                    del buf[:1]
                    continue
                break
            frame = bytes(buf[:total])
            if _crc_ok(frame, msg_id, body_end):
                out.append(frame)
                del buf[:total]
            else:
                self.skipped += 1
                del buf[:1]
        return out
