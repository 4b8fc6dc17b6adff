"""Faults of the controller itself: its process paused or killed on a schedule, and in
lockstep a model of how long a slower target computer would take to answer."""

from __future__ import annotations

from dataclasses import dataclass

KINDS = ("pause", "kill", "compute_delay")


@dataclass(frozen=True)
class ControllerFault:
    kind: str  # pause | kill
    t: float
    duration: float = 0.0  # pause only


@dataclass(frozen=True)
class ComputeDelay:
    """Lockstep only: the answer's send time is the sample's delivery time plus this delay.

    factor: the measured answer time (wall clock, sample written -> command read) times
    `factor`, to emulate a slower computer; fixed: a constant; trace: recorded delays in
    order, one per answered sample, cycled.
    """

    factor: float = 0.0
    fixed: float = 0.0  # s
    trace: tuple[float, ...] = ()

    def delay(self, answer_wall_s: float, index: int) -> float:
        if self.trace:
            return self.trace[index % len(self.trace)]
        return self.fixed if self.fixed else self.factor * answer_wall_s


@dataclass
class Transition:
    t: float
    action: str  # pause | resume | kill


def schedule(faults: tuple[ControllerFault, ...]) -> list[Transition]:
    """The process actions in time order."""
    out = []
    for f in faults:
        if f.kind == "pause":
            out += [Transition(f.t, "pause"), Transition(f.t + f.duration, "resume")]
        elif f.kind == "kill":
            out.append(Transition(f.t, "kill"))
    return sorted(out, key=lambda tr: tr.t)
