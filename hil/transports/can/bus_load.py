"""Bus load: the bits a classic CAN frame takes on a real bus, and the load over a window."""

from __future__ import annotations

from collections import deque

from hil.link import Frame

STANDARD_ID_MAX = 0x7FF
DEFAULT_BITRATE = 1_000_000


def frame_bits(dlc: int, extended: bool = False, data: bytes | None = None,
               can_id: int = 0) -> int:
    """Bits a classic data frame occupies on the wire, including the interframe space.

    Fixed fields: SOF 1, ID 11 (+ SRR, IDE, ID 18 extended), RTR, IDE/r1, r0, DLC 4, data,
    CRC 15 + 1, ACK 2, EOF 7, IFS 3 = 47 (67) + 8 dlc; stuffing from SOF to the CRC's end
    (34 (54) + 8 dlc bits): without `data` the worst case, floor((n - 1) / 4) stuff bits;
    with `data` (and `can_id`) the stuff bits of that exact frame.
    """
    fixed = (67 if extended else 47) + 8 * dlc
    if data is None:
        stuffed = (54 if extended else 34) + 8 * dlc
        return fixed + (stuffed - 1) // 4
    return fixed + _stuff_bits(_stuffed_region(can_id, extended, data[:dlc]))


def _stuffed_region(can_id: int, extended: bool, data: bytes) -> list[int]:
    def bits(value: int, n: int) -> list[int]:
        return [(value >> (n - 1 - i)) & 1 for i in range(n)]

    if extended:
        head = [0, *bits(can_id >> 18, 11), 1, 1, *bits(can_id & 0x3FFFF, 18), 0, 0, 0]
    else:
        head = [0, *bits(can_id, 11), 0, 0, 0]
    body = head + bits(len(data), 4) + [b for byte in data for b in bits(byte, 8)]
    return body + bits(_crc15(body), 15)


def _crc15(bits: list[int]) -> int:
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= 0x4599
    return crc


def _stuff_bits(bits: list[int]) -> int:
    """A stuff bit follows every 5 equal bits; it counts in the next run."""
    count, run, last = 0, 0, None
    for bit in bits:
        if bit == last:
            run += 1
        else:
            run, last = 1, bit
        if run == 5:
            count += 1
            run, last = 1, 1 - bit  # the inserted complement starts a new run
    return count


# frame_bits(dlc, extended) of every classic length, looked up once per frame
_WORST_BITS = {(dlc, ext): frame_bits(dlc, ext) for dlc in range(9) for ext in (False, True)}


class BusLoad:
    """Bits on the bus over a sliding window, at a bit rate: the load a real bus would see."""

    def __init__(self, bitrate: int = DEFAULT_BITRATE, window: float = 1.0,
                 exact_stuffing: bool = False) -> None:
        if bitrate <= 0 or window <= 0:
            raise ValueError("bitrate and window must be positive")
        self.bitrate, self.window, self.exact = bitrate, window, exact_stuffing
        self._recent: deque[tuple[float, int]] = deque()
        self._in_window = 0
        self.frames = self.bits = 0
        self.peak = 0.0
        self.first: float | None = None
        self.last: float | None = None

    def add(self, t: float, frame: Frame) -> int:
        """Account one frame seen at time t; returns its bits. Inline (a call per frame on
        both nodes): the same sums, window and peak as `_expire` then `load()`."""
        can_id = frame.can_id or 0
        data = frame.data
        extended = can_id > STANDARD_ID_MAX
        if self.exact:
            n = frame_bits(len(data), extended, data, can_id)
        else:  # the worst case depends on the length and the ID format only
            n = _WORST_BITS.get((len(data), extended)) or frame_bits(len(data), extended)
        self.frames += 1
        self.bits += n
        if self.first is None:
            self.first = t
        self.last = t
        recent = self._recent
        recent.append((t, n))
        in_window = self._in_window + n
        edge = t - self.window
        while recent[0][0] <= edge:
            in_window -= recent.popleft()[1]
            if not recent:
                break
        self._in_window = in_window
        load = in_window / (self.bitrate * self.window)
        if load > self.peak:
            self.peak = load
        return n

    def _expire(self, now: float) -> None:
        while self._recent and self._recent[0][0] <= now - self.window:
            self._in_window -= self._recent.popleft()[1]

    def load(self, now: float | None = None) -> float:
        """Fraction of the bit rate used over the window ending at `now` (default: last frame)."""
        if now is not None:
            self._expire(now)
        return self._in_window / (self.bitrate * self.window)

    def report(self, duration: float | None = None) -> dict:
        """Totals and loads; the mean is over `duration` (default: first to last frame)."""
        if duration is not None:
            span = duration
        elif self.first is not None and self.last is not None:
            span = self.last - self.first
        else:
            span = 0.0
        mean = self.bits / (self.bitrate * span) if span > 0 else 0.0
        return {"bitrate": self.bitrate, "window_s": self.window, "frames": self.frames,
                "bits": self.bits, "duration_s": span, "mean_load": mean,
                "peak_load": self.peak, "window_load": self.load()}
