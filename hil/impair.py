"""Link impairments: what happens to each frame on one direction of one link.

An `Impairment` decides each frame's fate (dropped, delivered late, corrupted, duplicated)
from its own seeded generator, so the same seed and the same frames give the same fates in
lockstep. A `DelayLine` holds the copies until they are due. Neither knows the protocol or
the clock: times are plain seconds given by the caller (simulated time in lockstep).
"""

from __future__ import annotations

import heapq
import math
import zlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypedDict

from hil.link import Frame

if TYPE_CHECKING:  # numpy is imported where it is used: the scenario loader imports this
    import numpy as np  # module before `hilbench run` forks its worker and starts the controller

DIRECTIONS = ("to_controller", "to_plant")
JITTER_KINDS = ("uniform", "normal", "lognormal", "trace")


@dataclass(frozen=True)
class Jitter:
    """Extra delay per frame, in seconds, added to the constant delay (total clipped at 0).

    uniform: U(low, high); normal: N(0, sigma); lognormal: exp(N(mu, sigma)) with mu, sigma
    of ln(ms); trace: the recorded delays in order, cycled.
    """

    kind: str
    low: float = 0.0
    high: float = 0.0
    sigma: float = 0.0
    mu: float = 0.0
    trace: tuple[float, ...] = ()

    def draw(self, rng: np.random.Generator, index: int) -> float:
        if self.kind == "uniform":
            return float(rng.uniform(self.low, self.high))
        if self.kind == "normal":
            return float(rng.normal(0.0, self.sigma))
        if self.kind == "lognormal":
            import numpy as np

            return float(np.exp(rng.normal(self.mu, self.sigma))) * 1e-3
        return self.trace[index % len(self.trace)]


@dataclass(frozen=True)
class BurstLoss:
    """Gilbert-Elliott: a good and a bad state, each with its own loss probability."""

    p_gb: float
    p_bg: float
    loss_good: float = 0.0
    loss_bad: float = 1.0


@dataclass(frozen=True)
class ImpairmentSpec:
    delay: float = 0.0  # s
    jitter: Jitter | None = None
    loss: float = 0.0
    burst: BurstLoss | None = None
    duplicate: float = 0.0
    reorder: bool = False
    corrupt: float = 0.0
    corrupt_bits: int = 1
    outages: tuple[tuple[float, float], ...] = ()

    @property
    def is_null(self) -> bool:
        """True when every frame is delivered at once, intact: the link can be bypassed."""
        return (self.delay == 0 and self.jitter is None and self.loss == 0
                and self.burst is None and self.duplicate == 0 and self.corrupt == 0
                and not self.outages)


@dataclass(slots=True)
class Copy:
    """One copy of a frame and its fate; `deliver_t` is None for a dropped frame (slots:
    a run makes one or more per frame, and the loop reads their fields several times)."""

    frame: Frame
    send_t: float
    deliver_t: float | None
    fate: str  # delivered | dropped | duplicated | corrupted
    frame_id: int
    copy: int = 0
    reason: str = ""
    send_wall: float = 0.0
    meta: dict = field(default_factory=dict)

    @property
    def due_t(self) -> float:
        """`deliver_t` of a copy that is on its way (delivered, duplicated, corrupted)."""
        if self.deliver_t is None:
            raise ValueError(f"frame {self.frame_id} copy {self.copy} was dropped: it has no "
                             "delivery time")
        return self.deliver_t


class _CopyBase(TypedDict):
    """The fields every copy of one frame shares."""

    frame: Frame
    send_t: float
    frame_id: int
    send_wall: float


def link_rng(seed: int, link: str, direction: str) -> np.random.Generator:
    """A generator per link direction: one stream each, stable across runs and versions."""
    import numpy as np

    key = [int(seed), zlib.crc32(link.encode()), DIRECTIONS.index(direction)]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(key)))


class Impairment:
    """Fates for the frames of one link direction, drawn in a fixed order per frame."""

    def __init__(self, spec: ImpairmentSpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        self.flip_rng = rng.spawn(1)[0]  # bit positions: drawn only for corrupted frames,
        self._bad = False                 # so on a stream of their own
        self._last_deliver = -math.inf
        self.frames = 0

    @property
    def spec(self) -> ImpairmentSpec:
        return self._spec

    @spec.setter
    def spec(self, spec: ImpairmentSpec) -> None:
        self._spec = spec
        self._null = spec.is_null  # asked per frame: `offer`'s shortcut

    def in_outage(self, t: float) -> bool:
        """[start, end), with the tolerance the loop uses for t = k h."""
        return any(start - 1e-9 <= t < end - 1e-9 for start, end in self.spec.outages)

    def offer(self, frame: Frame, send_t: float, meta: dict | None = None,
              send_wall: float = 0.0) -> list[Copy]:
        """The copies this frame becomes. The fate and delay draws happen for every frame,
        whatever its fate, so one frame's fate does not shift the draws of the next.

        A null spec draws nothing: no draw could change a fate or a time, and the generator
        is this direction's alone, so the copies are the same (`test_null_offer_...`)."""
        if self._null:
            return [self._intact(frame, send_t, meta, send_wall)]
        s, rng = self.spec, self.rng
        frame_id = self.frames
        self.frames += 1
        u_state, u_loss, u_corrupt, u_dup = rng.random(4)
        extra = ((s.jitter.draw(rng, frame_id), s.jitter.draw(rng, frame_id))
                 if s.jitter else (0.0, 0.0))
        if s.burst is not None:
            self._bad = (u_state >= s.burst.p_bg) if self._bad else (u_state < s.burst.p_gb)
        base = _CopyBase(frame=frame, send_t=send_t, frame_id=frame_id, send_wall=send_wall)
        meta = meta or {}
        if self.in_outage(send_t):
            return [Copy(deliver_t=None, fate="dropped", reason="outage", meta=meta, **base)]
        if s.burst is not None:
            p = s.burst.loss_bad if self._bad else s.burst.loss_good
            if u_loss < p:
                return [Copy(deliver_t=None, fate="dropped", reason="burst_loss", meta=meta,
                             **base)]
        elif u_loss < s.loss:
            return [Copy(deliver_t=None, fate="dropped", reason="loss", meta=meta, **base)]
        first = Copy(deliver_t=self._deliver_time(send_t, extra[0]), fate="delivered",
                     meta=meta, **base)
        if u_corrupt < s.corrupt:
            first.frame = Frame(self._flip(frame.data), frame.can_id)
            first.fate, first.reason = "corrupted", f"bits={s.corrupt_bits}"
        copies = [first]
        if u_dup < s.duplicate:
            copies.append(Copy(deliver_t=self._deliver_time(send_t, extra[1]), fate="duplicated",
                               copy=1, meta=dict(meta), **base))  # its own record of its fate
        return copies

    def _intact(self, frame: Frame, send_t: float, meta: dict | None,
                send_wall: float) -> Copy:
        """The one copy of a null spec: `_deliver_time(send_t, 0.0)` inlined (the same
        float: send_t + 0.0, kept behind the last delivery unless reordering is allowed)."""
        frame_id = self.frames
        self.frames = frame_id + 1
        t = send_t + 0.0
        last = self._last_deliver
        if t > last:
            self._last_deliver = t
        elif not self._spec.reorder:
            t = last
        return Copy(frame, send_t, t, "delivered", frame_id, 0, "", send_wall, meta or {})

    def _deliver_time(self, send_t: float, extra: float) -> float:
        s = self.spec
        t = send_t + max(0.0, s.delay + extra)
        if not s.reorder:  # FIFO: jitter may bunch frames up but never swaps them
            t = max(t, self._last_deliver)
        self._last_deliver = max(self._last_deliver, t)
        return t

    def _flip(self, data: bytes) -> bytes:
        out = bytearray(data)
        bits = self.flip_rng.choice(len(out) * 8, size=min(self.spec.corrupt_bits, len(out) * 8),
                               replace=False)
        for b in bits:
            out[b // 8] ^= 1 << (b % 8)
        return bytes(out)


class DelayLine:
    """Copies waiting for their delivery time; ties leave in the order they came."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Copy]] = []
        self.heap = self._heap  # the same list, read only: "anything waiting?" without a call
        self._n = 0

    def push(self, copy: Copy) -> None:
        heapq.heappush(self._heap, (copy.due_t, self._n, copy))
        self._n += 1

    def due(self, now: float) -> list[Copy]:
        heap = self._heap
        if not heap or heap[0][0] > now + 1e-12:  # most lockstep steps: nothing due
            return []
        out = []
        while heap and heap[0][0] <= now + 1e-12:
            out.append(heapq.heappop(heap)[2])
        return out

    def pop_due(self, now: float) -> Copy | None:
        """The first copy due by `now`, or None."""
        if self._heap and self._heap[0][0] <= now + 1e-12:
            return heapq.heappop(self._heap)[2]
        return None

    def next_due(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def __len__(self) -> int:
        return len(self._heap)
