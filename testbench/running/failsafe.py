"""The plant-side failsafe: what the plant does when no valid command comes (PX4's
offboard-loss timeout). Time is simulated time in both clocks."""

from __future__ import annotations

from dataclasses import dataclass, field

ACTIONS = ("hold", "zero", "command")


@dataclass(frozen=True)
class FailsafeSpec:
    timeout: float  # s without a valid command before the action
    action: str = "hold"  # hold the last command | zero every actuator | a given command
    command: dict[str, float] = field(default_factory=dict)


class Failsafe:
    """Tracks the last valid command; says when to engage and what to apply."""

    def __init__(self, spec: FailsafeSpec, actuators: list[str]) -> None:
        self.spec = spec
        self.actuators = actuators
        self.last_command_t = 0.0
        self.active = False
        self.activations = 0

    def command_arrived(self, t: float) -> bool:
        """Record a valid command; True when this ends an active failsafe."""
        self.last_command_t = t
        ended, self.active = self.active, False
        return ended

    def due(self, t: float) -> bool:
        """True once, at the first step at or after the timeout ran out."""
        if self.active or t - self.last_command_t < self.spec.timeout - 1e-9:
            return False
        self.active = True
        self.activations += 1
        return True

    def values(self) -> dict[str, float] | None:
        """The actuator values to apply on engaging (None: keep the last command)."""
        if self.spec.action == "zero":
            return {name: 0.0 for name in self.actuators}
        if self.spec.action == "command":
            return {name: self.spec.command.get(name, 0.0) for name in self.actuators}
        return None
