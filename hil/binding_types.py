"""What a binding is, apart from how its file is read: signals, solver settings, the binding.

A leaf module, so that the transports' interface can name these types without importing the
loader (which asks the transport registry for the transport's own section).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Signal:
    """One bound signal, whatever the transport: `scale` and `limits` matter for actuators;
    `channel` is MAVLink's index into HIL_ACTUATOR_CONTROLS; `message`, `signal` and
    `status` are where a DBC carries it (CAN)."""

    name: str
    group: str
    var: str
    unit: str = ""
    channel: int = -1
    scale: float = 1.0
    limits: tuple[float, float] = (-math.inf, math.inf)
    message: str = ""
    signal: str = ""
    status: str | None = None  # CAN actuators: the status message of the thruster node

    def clip(self, value: float) -> float:
        """Clip a physical value to the binding's limits."""
        lo, hi = self.limits
        return min(max(value, lo), hi)

    def to_physical(self, control: float) -> float:
        """Normalised command (-1..1) -> plant input, clipped to the binding's limits."""
        lo, hi = self.limits
        return min(max(control * self.scale, lo), hi)

    def to_normalised(self, value: float) -> float:
        """Plant input -> normalised command, clipped to -1..1 as the MAVLink spec asks."""
        return min(max(value / self.scale, -1.0), 1.0)


@dataclass(frozen=True)
class SolverSettings:
    """How a model-exchange FMU is integrated between communication points.

    `interface` picks co-simulation or model exchange when an FMU has both (auto: CS first,
    the exporter's own solver); `step` is the fixed step of euler/rk4 and the maximum step of
    CVode (default: the communication step); inputs are held constant between communication
    points (`hold = "zoh"`, the only hold the loop can honour without future commands).
    """

    interface: str = "auto"
    method: str = "cvode"
    step: float | None = None
    rtol: float = 1e-6
    hold: str = "zoh"


@dataclass(frozen=True)
class Binding:
    path: Path
    fmu: str
    fmi_version: int
    vehicle: str
    state: dict[str, Signal] = field(default_factory=dict)
    actuators: dict[str, Signal] = field(default_factory=dict)
    parameters: dict[str, Signal] = field(default_factory=dict)
    solver: SolverSettings = field(default_factory=SolverSettings)
    transport: str = "mavlink"
    transport_binding: Any = None  # the transport's own section (CAN: the DBC mapping)

    def all_signals(self) -> list[Signal]:
        return [*self.state.values(), *self.actuators.values(), *self.parameters.values()]

    def fmu_path(self) -> Path | None:
        """Path of a third-party FMU, or None when `fmu` names a built-in plant."""
        if self.fmu.endswith(".fmu"):
            p = Path(self.fmu)
            return p if p.is_absolute() else (self.path.parent / p).resolve()
        return None
