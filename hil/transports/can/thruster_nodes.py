"""Thruster nodes emulated on the plant side, between the CAN command frames and the FMU.

A real ROV's thrusters are CAN nodes with their own controller (an ESC): each keeps the last
set-point it received, answers every command with a status frame, reports status at its own
rate, and can fail. The bench therefore puts one `ThrusterNode` per actuator between
THRn_CMD and the FMU input thrust_cmd_n, so a dead, stuck or weakened thruster is a property
of the node, not of the controller or the plant model.

Node model (docs/can_protocol.md "Thruster nodes"), per node with T the applied thrust the
FMU reports (output thrust_n, after its saturation and lag) and T_max = thrust_max:

- output to the FMU: the set-point (Enable = 0: 0); dead: 0; stuck: the set-point it had
  when the fault began; degraded: clip(set-point, +-scale T_max). With a `timeout`, no
  command for that long: 0 and FaultTimeout.
- propeller law T = k n |n| with k = T_max / n_max^2, so rpm = sign(T) n_max sqrt(|T| / T_max)
  (n_max = 3500 rpm at 500 N, inside the DBC's +-6000 rpm);
- current from momentum theory (shaft power ~ |T|^1.5):
  I = I_idle + (I_max - I_idle) (|T| / T_max)^1.5  (0.5 A idle, 60 A at 500 N; 48 V bus);
- winding temperature, first order toward ambient plus a rise ~ I^2:
  theta' = (theta_amb + dTheta_max (I / I_max)^2 - theta) / tau_th
  (10 degC water, +60 K at I_max, tau_th = 60 s), integrated exactly between updates;
- fault bits: FaultSaturated when the set-point is beyond the node's limit (T_max, or
  scale T_max when degraded), FaultOvercurrent at I >= 80 A, FaultOvertemp at >= 90 degC,
  FaultTimeout as above. A dead node sends nothing.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

KINDS = ("dead", "stuck", "degraded")
STATUS_SIGNALS = ("Thrust", "Rpm", "Current", "Temperature", "FaultOvercurrent",
                  "FaultOvertemp", "FaultSaturated", "FaultTimeout", "Counter")


@dataclass(frozen=True)
class ThrusterFault:
    """One scheduled fault of node `node` (1-based, THRn) on [start, end)."""

    node: int
    kind: str
    start: float = 0.0
    end: float = math.inf
    scale: float = 1.0  # degraded: fraction of thrust_max still available
    index: int = -1  # entry in the scenario's [[thruster_faults]], for messages

    def active(self, t: float) -> bool:
        return self.start - 1e-9 <= t < self.end - 1e-9

    def describe(self) -> str:
        extra = f" (scale {self.scale:g})" if self.kind == "degraded" else ""
        end = "" if math.isinf(self.end) else f" until {self.end:g} s"
        return f"thruster {self.node} {self.kind}{extra}{end}"


@dataclass(frozen=True)
class NodeSettings:
    """The electrical and thermal model of a node and how often it reports."""

    status_hz: float = 10.0  # own status rate (sample time); 0 = only answers to commands
    thrust_max: float = 500.0  # N, the plant's limit (params.toml thrust_max)
    rpm_max: float = 3500.0  # rpm at thrust_max
    current_idle: float = 0.5  # A
    current_max: float = 60.0  # A at thrust_max
    temp_ambient: float = 10.0  # degC
    temp_rise_max: float = 60.0  # K, steady rise at current_max
    temp_tau: float = 60.0  # s
    overcurrent: float = 80.0  # A
    overtemp: float = 90.0  # degC
    timeout: float | None = None  # s without a command -> stop; None: no node timeout

    def rpm(self, thrust: float) -> float:
        return math.copysign(self.rpm_max * math.sqrt(min(abs(thrust), 1e9) / self.thrust_max),
                             thrust)

    def current(self, thrust: float) -> float:
        frac = abs(thrust) / self.thrust_max
        return self.current_idle + (self.current_max - self.current_idle) * frac ** 1.5

    def temp_target(self, current: float) -> float:
        return self.temp_ambient + self.temp_rise_max * (current / self.current_max) ** 2


@dataclass
class ThrusterNode:
    """One node: its set-point, its faults, its thermal state and its status schedule."""

    number: int  # 1-based
    name: str  # actuator signal name in the binding, e.g. thrust_1
    status_message: str
    settings: NodeSettings = field(default_factory=NodeSettings)
    faults: list[ThrusterFault] = field(default_factory=list)
    setpoint: float = 0.0
    enabled: bool = True
    counter: int = 0
    last_command_t: float | None = None
    temperature: float | None = None
    _held: float | None = None
    _fault: ThrusterFault | None = None
    _temp_t: float | None = None
    _next_status: float = 0.0

    def fault(self, t: float) -> ThrusterFault | None:
        if not self.faults:  # the usual node: asked ~90 times a sample, no generator
            return None
        return next((f for f in self.faults if f.active(t)), None)

    def update(self, t: float) -> None:
        """Move to the fault active at t (a stuck node latches its set-point on entry)."""
        now = self.fault(t)
        if now is self._fault:
            return
        if now is not None and now.kind == "stuck":
            self._held = self._commanded()
        if now is not None and now.kind == "dead":
            self.setpoint, self.enabled = 0.0, True  # it forgets; back up at 0
        if now is None or now.kind != "stuck":
            self._held = None
        self._fault = now

    def _commanded(self) -> float:
        return self.setpoint if self.enabled else 0.0

    def command(self, t: float, setpoint: float, enable: bool, counter: int) -> bool:
        """Take a THRn_CMD; False when the node is dead (it neither acts nor answers)."""
        self.update(t)
        if self._fault is not None and self._fault.kind == "dead":
            return False
        self.setpoint, self.enabled, self.counter = float(setpoint), bool(enable), int(counter)
        self.last_command_t = t
        return True

    def limit(self) -> float:
        f = self._fault
        scale = f.scale if f is not None and f.kind == "degraded" else 1.0
        return scale * self.settings.thrust_max

    def timed_out(self, t: float) -> bool:
        s = self.settings
        if s.timeout is None:
            return False
        since = self.last_command_t if self.last_command_t is not None else 0.0
        return t - since > s.timeout + 1e-9

    def output(self, t: float) -> float:
        """The thrust set-point this node gives the FMU at t."""
        self.update(t)
        f = self._fault
        if f is not None and f.kind == "dead":
            return 0.0
        if f is not None and f.kind == "stuck":
            return float(self._held or 0.0)
        if self.timed_out(t):
            return 0.0
        u = self._commanded()
        if f is not None and f.kind == "degraded":
            lim = self.limit()
            u = min(max(u, -lim), lim)
        return u

    def alive(self, t: float) -> bool:
        self.update(t)
        return self._fault is None or self._fault.kind != "dead"

    def thermal(self, t: float, applied: float) -> float:
        """Advance the winding temperature to t (exact first-order step); returns it."""
        s = self.settings
        target = s.temp_target(s.current(applied))
        if self.temperature is None or self._temp_t is None:
            self.temperature, self._temp_t = s.temp_ambient, t
        dt = t - self._temp_t
        if dt > 0:
            self.temperature += (target - self.temperature) * (1.0 - math.exp(-dt / s.temp_tau))
            self._temp_t = t
        return self.temperature

    def status(self, t: float, applied: float) -> dict[str, float] | None:
        """The THRn_STATUS signals at t, or None when dead (a dead node is silent)."""
        if not self.alive(t):
            return None
        s = self.settings
        current = s.current(applied)
        temp = self.thermal(t, applied)
        commanded = self._held if self._held is not None else self._commanded()
        return {
            "Thrust": applied,
            "Rpm": s.rpm(applied),
            "Current": current,
            "Temperature": temp,
            "FaultOvercurrent": float(current >= s.overcurrent),
            "FaultOvertemp": float(temp >= s.overtemp),
            "FaultSaturated": float(abs(commanded) > self.limit() + 1e-9),
            "FaultTimeout": float(self.timed_out(t)),
            "Counter": float(self.counter),
        }

    def periodic_due(self, t: float) -> bool:
        """True once per 1/status_hz of sample time (the node's own status rate)."""
        hz = self.settings.status_hz
        if hz <= 0 or t < self._next_status - 1e-9:
            return False
        self._next_status = (math.floor(t * hz + 1e-9) + 1) / hz
        return True


class ThrusterBank:
    """The six nodes, addressed by command message; `events` hears fault transitions."""

    def __init__(self, actuators: Sequence[tuple[str, str, str]],
                 settings: NodeSettings | Sequence[NodeSettings] | None = None,
                 faults: Sequence[ThrusterFault] = (),
                 events: Callable[..., None] | None = None) -> None:
        """`actuators`: (actuator name, command message, status message) for THR1..THRn."""
        n = len(actuators)
        if settings is None or isinstance(settings, NodeSettings):
            per_node = [settings or NodeSettings()] * n
        else:
            per_node = list(settings)
            if len(per_node) != n:
                raise ValueError(f"{len(per_node)} node settings for {n} thrusters")
        bad = [f for f in faults if not 1 <= f.node <= n]
        if bad:
            raise ValueError(f"thruster fault on node {bad[0].node}: nodes are 1..{n}")
        self.nodes = [ThrusterNode(i + 1, name, status, per_node[i],
                                   [f for f in faults if f.node == i + 1])
                      for i, (name, _cmd, status) in enumerate(actuators)]
        self.by_command = {cmd: self.nodes[i] for i, (_n, cmd, _s) in enumerate(actuators)}
        self.by_name = {node.name: node for node in self.nodes}
        self.events = events
        self._reported: dict[int, ThrusterFault | None] = {node.number: None
                                                           for node in self.nodes}

    def transitions(self, t: float) -> None:
        """Bring every node to t and report faults that began or ended (once each)."""
        for node in self.nodes:
            node.update(t)
            now = node.fault(t)
            ended, started = self._reported[node.number], now
            if ended is started:
                continue
            self._reported[node.number] = now
            if self.events is None:
                continue
            if ended is not None:
                self.events(t, "thruster_fault_end", f"{ended.describe()}: ended",
                            details={"node": node.number, "kind": ended.kind})
            if started is not None:
                self.events(t, "thruster_fault", started.describe(),
                            details={"node": node.number, "kind": started.kind,
                                     "scale": started.scale})

    def outputs(self, t: float) -> dict[str, float]:
        return {node.name: node.output(t) for node in self.nodes}
