"""The MAVLink audit detector: what a receiver of one link direction can tell from the bytes.

Why in the transport: only MAVLink knows how a datagram parses and where its sequence
counter is, so the audit (``testbench/audit``) gets link quality from here without
importing pymavlink.

Every delivered record is one datagram parsed by a pymavlink receiver (robust parsing;
parser state reset between datagrams, as datagram boundaries are real). A datagram that
yields a bad message, an unknown message id (its CRC cannot be checked) or nothing =
corrupted. The ``seq`` of the valid messages, per (system, component), is unwrapped (8 bit,
``hil.seq_audit.SeqStream``). A corrupted frame's seq is unknown, so it is lost in the seq
stream: ``lost`` counts frames the receiver never got intact and ``dropped_est`` = lost -
corrupted those that never arrived at all. loss_ratio = lost / (valid - duplicated + lost).

Fast path (why: pymavlink's parse of every frame was most of an audit's time): a datagram
that is exactly one unsigned MAVLink 2 frame of a known message with a good CRC is what
pymavlink would accept whole, so its header fields come from its bytes and its CRC from
``crc_mcrf4xx``'s two C calls, inline; only the sample marker's timestamp is unpacked from
its payload. Anything else (signed, MAVLink 1, several frames, a bad length, CRC or id)
goes the pymavlink way (``fast=False`` sends every datagram there; the tests compare both
on real logs).
"""

from __future__ import annotations

import binascii
import tomllib
from typing import Any

from pymavlink.dialects.v20 import common as mav

from hil.seq_audit import LinkEvents, SeqStream
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.links.base import BITS_PER_BYTE

_UNPROVEN = (mav.MAVLink_bad_data, mav.MAVLink_unknown)
_V2_OVERHEAD = 12  # 10 header bytes + 2 CRC bytes
# CRC-16/MCRF4XX is CRC-16/XMODEM (binascii.crc_hqx, in C) on bit-reversed bytes, reversed
_REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


_crc_hqx = binascii.crc_hqx
# per known message id: its CRC_EXTRA byte, bit-reversed (as crc_mcrf4xx feeds crc_hqx)
_EXTRA_REV = {i: bytes((_REV8[c.crc_extra],)) for i, c in mav.mavlink_map.items()}


def _rev16(v: int) -> int:
    return (_REV8[v & 0xFF] << 8) | _REV8[v >> 8]


def crc_mcrf4xx(data: bytes, crc: int = 0xFFFF) -> int:
    """The MAVLink checksum (CRC-16/MCRF4XX) of `data`, at C speed without a dependency."""
    return _rev16(binascii.crc_hqx(data.translate(_REV8), _rev16(crc)))


def _stamp_reader(cls: Any) -> tuple[Any, int, float] | None:
    """How to read a marker's own timestamp from its payload: (unpacker, index in the
    unpacked tuple, scale to s) for `time_usec`, else `time_boot_ms`; None: neither."""
    for name, scale in (("time_usec", 1e-6), ("time_boot_ms", 1e-3)):
        if name in cls.fieldnames:
            order = cls.orders[cls.fieldnames.index(name)]
            if cls.lengths[order] != 1:
                return None
            return cls.unpacker, sum(cls.lengths[:order]), scale
    return None


class MavlinkDetector:
    """What a MAVLink receiver of one link direction can tell from the bytes it got.

    `baud`: the run's serial line (from the scenario the log carries); then the report says
    how much of the line's time the delivered frames took (10 bits per byte) over the span
    between the first and the last delivery, in the log's time (simulated in lockstep).

    `marker`: the message that marks a sample (the binding's message map, from the log)."""

    def __init__(self, baud: int = 0, marker: str = "ODOMETRY", fast: bool = True) -> None:
        self.marker = marker
        self.fast = fast
        cls = next((c for c in mav.mavlink_map.values() if c.msgname == marker), None)
        self._marker_id = cls.id if cls is not None else -1
        self._stamp = _stamp_reader(cls) if cls is not None else None
        self.mav = mav.MAVLink(None)
        self.mav.robust_parsing = True
        self.streams: dict[tuple[int, int], SeqStream] = {}
        self.events = LinkEvents()
        self.received = self.corrupted = self.signed = 0
        self.baud = baud
        self._bytes = 0
        self._first: float | None = None  # first and last delivery
        self._last = 0.0

    def feed(self, t: float, raw: bytes, record: dict | None = None) -> float | None:
        """One delivered datagram; returns the sample time of an intact sample marker in it
        (its own stamp: `time_usec`, or `time_boot_ms`)."""
        self.received += 1
        n = len(raw)
        self._bytes += n
        if self._first is None:
            self._first = t
        self._last = t
        if n > 2 and raw[0] == 0xFD and raw[2] & 0x01:
            self.signed += 1
        if self.fast and n >= _V2_OVERHEAD and raw[0] == 0xFD and raw[2] == 0 \
                and raw[1] == n - _V2_OVERHEAD:
            msgid = raw[7] | (raw[8] << 8) | (raw[9] << 16)
            extra = _EXTRA_REV.get(msgid)  # None: an unknown id, its CRC cannot be checked
            # crc_mcrf4xx(frame + CRC_EXTRA) == the stored CRC, both sides bit-reversed
            # (rev16 is its own inverse): C calls only, once per frame
            if extra is not None and _crc_hqx(extra, _crc_hqx(raw[1:-2].translate(_REV8),
                                                              0xFFFF)) == \
                    (_REV8[raw[-2]] << 8) | _REV8[raw[-1]]:
                return self._feed_plain(t, raw, raw[4], (raw[5], raw[6]), msgid)
        return self._feed_parsed(t, raw)

    def _feed_plain(self, t: float, raw: bytes, seq: int, key: tuple[int, int],
                    msgid: int) -> float | None:
        """A datagram pymavlink would accept as one unsigned MAVLink 2 frame (length, known
        id, CRC all good): its header from the bytes, the marker's stamp from its payload."""
        st = self.streams.get(key)
        if st is None:
            st = self.streams[key] = SeqStream()
        st.see(seq, t, self.events)
        if msgid != self._marker_id:
            return None
        if self._stamp is None:  # a marker without a timestamp field: as pymavlink reads it
            return self._marker_t([self.mav.decode(bytearray(raw))])
        unpacker, index, scale = self._stamp
        payload = raw[10:-2].ljust(unpacker.size, b"\0")[:unpacker.size]
        return unpacker.unpack(payload)[index] * scale

    def _marker_t(self, good: list) -> float | None:
        for m in good:
            if m.get_type() == self.marker:
                usec = getattr(m, "time_usec", None)
                return usec * 1e-6 if usec is not None else m.time_boot_ms * 1e-3
        return None

    def _feed_parsed(self, t: float, raw: bytes) -> float | None:
        """The pymavlink way: parse the datagram whole (every frame the fast path refuses)."""
        parsed, raised, leftover = mc.parse_datagram(self.mav, raw)
        # an incomplete frame (the datagram ends inside it) or a parser error: drop it all
        msgs = None if raised or leftover else parsed
        # an unknown message id cannot be CRC-checked (no CRC_EXTRA): its header is unproven
        good = [m for m in msgs or () if not isinstance(m, _UNPROVEN)]
        bad = msgs is None or len(good) < len(msgs)
        if bad or not good:
            self.corrupted += 1
            self.events.add("corrupted", t, 1)
        for m in good:
            key = (m.get_srcSystem(), m.get_srcComponent())
            st = self.streams.get(key)
            if st is None:
                st = self.streams[key] = SeqStream()
            st.see(m.get_seq(), t, self.events)
        return self._marker_t(good)

    def report(self) -> dict[str, Any]:
        tot = {k: sum(s.report()[k] for s in self.streams.values())
               for k in ("valid", "lost", "duplicated", "reordered")}
        denom = tot["valid"] - tot["duplicated"] + tot["lost"]
        out = {"received": self.received, "corrupted": self.corrupted, **tot,
               "dropped_est": max(0, tot["lost"] - self.corrupted),
               "loss_ratio": tot["lost"] / denom if denom > 0 else None,
               "receiver_errors": self.mav.total_receive_errors,
               "streams": {f"{a}/{b}": s.report() for (a, b), s in self.streams.items()}}
        if self.signed:
            out["signed"] = self.signed
        if self.baud:
            busy = self._bytes * BITS_PER_BYTE / self.baud
            span = self._last - self._first if self._first is not None else 0.0
            out["wire"] = {"baud": self.baud, "bytes": self._bytes, "busy_s": busy,
                           "span_s": span, "utilisation": busy / span if span > 0 else None}
        return out

    @staticmethod
    def legacy_sample_t(record: dict) -> float | None:
        """The sample a link record marks, for logs written before records carried
        ``sample_t``: the ODOMETRY's ``time_usec`` (s). Not used on newer logs."""
        usec = (record.get("fields") or {}).get("time_usec")
        if record.get("msg_type") == "ODOMETRY" and isinstance(usec, int):
            return usec * 1e-6
        return None


SCENARIO_ATTACHMENT = "scenario.toml"  # the name the run's log gives the scenario it ran


def baud_of(attachments: dict[str, bytes]) -> int:
    """The baud rate of the run's serial line, from the scenario in the log (0: not serial,
    or not known)."""
    try:
        doc = tomllib.loads(attachments.get(SCENARIO_ATTACHMENT, b"").decode())
        text = doc.get("link", {}).get("address", "")
        from hil.transports.mavlink.links.base import Address

        address = Address.parse(text)
    except (ValueError, AttributeError, UnicodeDecodeError):
        return 0
    return address.baud if address.scheme == "serial" else 0
