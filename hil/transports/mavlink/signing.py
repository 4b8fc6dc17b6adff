"""MAVLink 2 message signing (https://mavlink.io/en/guide/message_signing.html): the key
file, signing what a codec sends, and checking what a receiver gets.

Why our own check rather than pymavlink's `check_signature`: pymavlink records a stream's
timestamp before it compares the signature, so one forged frame with a timestamp far in the
future would make every later genuine frame of that stream look like a replay. Here the
signature is checked first and only a valid frame moves its stream on, as the spec says:
per stream (system, component, link id) the timestamp must grow; a new stream is accepted
when at most one minute behind our own timestamp; our timestamp follows the newest valid one.
Timestamps are 10 microsecond units since 1 January 2015 (GMT), from the wall clock.

The secret is read from the file the scenario names, never logged or put in any message.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

KEY_BYTES = 32
EPOCH_2015 = 1420070400  # 1 January 2015, seconds since 1970
NEW_STREAM_WINDOW = 6000 * 1000  # one minute, in 10 microsecond units
SIGNED = 0x01  # incompat_flags: the frame carries a signature
SIGNATURE_BYTES = 13  # link id (1), timestamp (6), signature (6)


def now_stamp() -> int:
    """The wall clock as a signing timestamp."""
    return int((time.time() - EPOCH_2015) * 100_000)


def key_problem(path: str | Path) -> str | None:
    """What is wrong with a key file, in a few words (its size, never its content)."""
    p = Path(path)
    try:
        if not p.is_file():
            return "no such file" if not p.exists() else "not a regular file"
        size = p.stat().st_size
    except OSError as exc:
        return f"unreadable: {exc.strerror}"
    if size != KEY_BYTES:
        return f"{size} bytes"
    try:
        with p.open("rb"):
            pass
    except OSError as exc:
        return f"unreadable: {exc.strerror}"
    return None


def read_key(path: str | Path) -> bytes:
    """The 32-byte secret in `path`; ValueError naming the file, its size and what was
    expected (never its content)."""
    p = Path(path)
    try:
        if not p.is_file():
            raise ValueError(f"{p}: not a regular file (expected a file holding the "
                             f"{KEY_BYTES}-byte MAVLink 2 secret key)")
        size = p.stat().st_size
        if size != KEY_BYTES:
            raise ValueError(f"{p}: {size} bytes; expected exactly {KEY_BYTES} bytes (the "
                             "MAVLink 2 secret key)")
        data = p.read_bytes()
    except OSError as exc:
        raise ValueError(f"{p}: cannot read the signing key ({exc.strerror})") from None
    if len(data) != KEY_BYTES:
        raise ValueError(f"{p}: {len(data)} bytes; expected exactly {KEY_BYTES} bytes")
    return data


def sign_outgoing(mav, key: bytes, link_id: int = 0) -> None:
    """Make a pymavlink `MAVLink` sign everything it packs (its timestamp starts at now and
    grows by one per frame; `stamp` keeps it up with the clock)."""
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = now_stamp()


def stamp(mav) -> None:
    """Before packing: never behind the wall clock (the spec's timestamp rule)."""
    now = now_stamp()
    if mav.signing.timestamp < now:
        mav.signing.timestamp = now


class Verifier:
    """Checks the signature of received frames, one frame per call."""

    def __init__(self, key: bytes) -> None:
        self._key = key
        self._streams: dict[tuple[int, int, int], int] = {}
        self.timestamp = now_stamp()
        self.counts = {"signed_ok": 0, "unsigned": 0, "bad_signature": 0, "replayed": 0}

    def check(self, data: bytes) -> str | None:
        """None if `data` is one validly signed MAVLink 2 frame, else why not: `unsigned`,
        `bad_signature` or `replayed` (counted)."""
        why = self._why(data)
        self.counts["signed_ok" if why is None else why] += 1
        return why

    def _why(self, data: bytes) -> str | None:
        if len(data) < 12 + SIGNATURE_BYTES or data[0] != 0xFD or not data[2] & SIGNED:
            return "unsigned"
        if len(data) != 12 + data[1] + SIGNATURE_BYTES:
            return "bad_signature"
        if hashlib.sha256(self._key + data[:-6]).digest()[:6] != data[-6:]:
            return "bad_signature"
        ts = int.from_bytes(data[-12:-6], "little")
        key = (data[5], data[6], data[-13])
        last = self._streams.get(key)
        if last is not None and ts <= last:
            return "replayed"
        if last is None and ts + NEW_STREAM_WINDOW < self.timestamp:
            return "replayed"
        self._streams[key] = ts
        self.timestamp = max(self.timestamp, ts)
        return None
