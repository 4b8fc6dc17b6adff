"""The Foxglove topics of a run, written beside the hilbench topics through the run's writer.

Why at the sample rate: the pose a viewer needs changes at the rate the controller sees it,
and a message per plant step would cost the lockstep run its speed (issue 15). So the
recorder hands every state here, and one comparison per plant step decides whether a sample
instant has come; the scene is written once when the run starts and again only when it
changes (a telemetry reference grows its path in pieces of `PATH_PIECE_S`).

Topics (JSON, with the JSON Schemas of testbench.foxglove.wellknown):

``/foxglove/tf_static``   foxglove.FrameTransform  map -> world, once
``/foxglove/tf``          foxglove.FrameTransform  world -> vehicle, each sample
``/foxglove/pose``        foxglove.PoseInFrame     the vehicle in world, each sample
``/foxglove/reference``   foxglove.PoseInFrame     the reference in world, each sample it has one
``/foxglove/scene``       foxglove.SceneUpdate     reference path, the vehicle's task objects
``/foxglove/location``    foxglove.LocationFix     vehicles with a geodetic origin, each sample
``/foxglove/signals``     hilbench.Signals         every state and actuator signal and the
                                                   reference as flat fields, each sample
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Protocol

from testbench.foxglove import scene as sc
from testbench.foxglove.wellknown import schema

TOPIC_TF_STATIC = "/foxglove/tf_static"
TOPIC_TF = "/foxglove/tf"
TOPIC_POSE = "/foxglove/pose"
TOPIC_REFERENCE = "/foxglove/reference"
TOPIC_SCENE = "/foxglove/scene"
TOPIC_LOCATION = "/foxglove/location"
TOPIC_SIGNALS = "/foxglove/signals"
SCHEMA_SIGNALS = "hilbench.Signals"
FT, PIF, SU, LF = ("foxglove.FrameTransform", "foxglove.PoseInFrame", "foxglove.SceneUpdate",
                   "foxglove.LocationFix")
REF_AXES = ("x", "y", "z", "psi")
PATH_PIECE_S = 2.0  # a telemetry reference's path: one new scene entity per piece of sim time


class Writer(Protocol):
    """What is needed of testbench.log.writer.RunLogWriter."""

    def channel(self, topic: str, schema_name: str, schema: dict[str, Any]) -> int: ...

    def write(self, channel_id: int, log_time_s: float, msg: Mapping[str, Any],
              wall_s: float | None = None) -> None: ...


class Sink(Protocol):
    """A second place the messages go (testbench.foxglove.live.LiveServer)."""

    def add(self, topic: str, schema_name: str, schema: dict[str, Any]) -> None: ...

    def log(self, topic: str, t: float, msg: Mapping[str, Any], latched: bool = False) -> None:
        ...


def signal_fields(state: list[str], actuators: list[str]) -> list[str]:
    """The flat fields of /foxglove/signals: state, actuators, then the reference axes."""
    return [*state, *actuators, *(f"ref_{a}" for a in REF_AXES)]


def signals_schema(names: list[str]) -> dict[str, Any]:
    """Flat fields, one per signal, so Foxglove's Plot panel lists them."""
    num = {"type": ["number", "null"]}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": SCHEMA_SIGNALS, "type": "object",
            "description": "state and actuator signals (binding names) and the reference "
                           "(ref_<axis>) at one sample; null when not finite or not known yet",
            "properties": {"t": {"type": "number", "description": "simulation time, s"},
                           **{n: {**num} for n in names}},
            "required": ["t"]}


class FoxgloveViews:
    """Writes the Foxglove topics of one run; `sink` also gets every message (--live)."""

    def __init__(self, writer: Writer, period: float, state: list[str], actuators: list[str],
                 reference: Any = None, telemetry_reference: bool = False,
                 vehicle: str = "", origin: Any = None, duration: float = 0.0,
                 sink: Sink | None = None) -> None:
        self.w, self.sink, self.period = writer, sink, period
        self.wall_s: float | None = None  # set while the recorder writes a held record
        self._reference = reference
        self._tele_ref = telemetry_reference
        self._vehicle, self._origin, self._duration = vehicle, origin, duration
        self._fields = signal_fields(state, actuators)
        self._row: dict[str, float | None] = dict.fromkeys(self._fields)
        self._ref: dict[str, float] = {}
        self._k = 0  # the next sample index
        self._heading = 0.0
        self._last_xy: tuple[float, float] | None = None
        self._table: list[tuple[float, float, float]] = []  # named reference per sample
        self._piece: list[list[float]] = []
        self._pieces = 0
        topics = {TOPIC_TF_STATIC: FT, TOPIC_TF: FT, TOPIC_POSE: PIF, TOPIC_REFERENCE: PIF,
                  TOPIC_SCENE: SU}
        if origin is not None:  # the flat-earth rule the transport's HIL_GPS uses
            from hil.transports.mavlink.messages.geodetic import to_geodetic

            self._to_geodetic = to_geodetic
            topics[TOPIC_LOCATION] = LF
        self._ch = {t: self._channel(t, n, schema(n)) for t, n in topics.items()}
        # what the first sample needs is made now, before the controller waits for it
        maker = sc.VEHICLE_SCENES.get(vehicle)
        self._vehicle_scene = maker() if maker is not None else None
        if reference is not None and not telemetry_reference:
            self._table = sc.reference_table(reference, period, duration)
        self._ch[TOPIC_SIGNALS] = self._channel(TOPIC_SIGNALS, SCHEMA_SIGNALS,
                                                signals_schema(self._fields))

    def _channel(self, topic: str, name: str, sch: dict[str, Any]) -> int:
        if self.sink is not None:
            self.sink.add(topic, name, sch)
        return self.w.channel(topic, name, sch)

    def _put(self, topic: str, t: float, msg: Mapping[str, Any], latched: bool = False) -> None:
        wall = self.wall_s
        if wall is None:
            self.w.write(self._ch[topic], t, msg)
        else:  # a record the recorder held: the wall time it was made at
            self.w.write(self._ch[topic], t, msg, wall)
        if self.sink is not None:
            self.sink.log(topic, t, msg, latched)

    # -- what the recorder hands on --------------------------------------------------------
    def state(self, t: float, signals: Mapping[str, float]) -> None:
        """Every plant state; only a sample instant writes anything."""
        if t < self._k * self.period - 1e-9:
            return
        self._k = math.floor(t / self.period + 1e-6) + 1
        if self._k == 1:
            self._start(t, signals)
        self._sample(t, signals)

    def inputs(self, signals: Mapping[str, float]) -> None:
        """A command as applied: its values show in the next sample's signals."""
        for name, v in signals.items():
            if name in self._row:
                self._row[name] = v

    def telemetry(self, name: str, value: float) -> None:
        """The controller's reported reference (ref_x, ...), when the scenario tracks it."""
        if self._tele_ref and name.startswith("ref_") and name[4:] in REF_AXES:
            self._ref[name[4:]] = value

    # -- the messages ----------------------------------------------------------------------
    def _start(self, t: float, signals: Mapping[str, float]) -> None:
        self._put(TOPIC_TF_STATIC, t, sc.transform(
            t, sc.MAP, sc.WORLD, {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                  "orientation": sc.MAP_TO_WORLD}), latched=True)
        entities = []
        if self._table:
            step = max(1, len(self._table) // 400)
            path = [[x, y, 0.0] for x, y, _ in self._table[::step]]
            entities.append(sc.line_entity(t, "reference", path, sc.PATH_COLOR))
        if self._vehicle_scene is not None:
            entities += self._vehicle_scene(t, signals)
        if entities:
            self._put(TOPIC_SCENE, t, sc.scene_update(entities), latched=True)

    def _sample(self, t: float, signals: Mapping[str, float]) -> None:
        p = sc.pose(signals, self._track_heading(signals))
        self._put(TOPIC_TF, t, sc.transform(t, sc.WORLD, sc.VEHICLE, p))
        self._put(TOPIC_POSE, t, sc.pose_in_frame(t, p))
        ref = self._reference_now(t)
        if ref:
            self._put(TOPIC_REFERENCE, t, sc.pose_in_frame(t, sc.pose(ref)))
            if self._tele_ref:
                self._grow_path(t, ref)
        if self._origin is not None:
            g = signals.get
            lat, lon, alt = self._to_geodetic(self._origin, g("x", 0.0), g("y", 0.0),
                                              g("z", 0.0))
            self._put(TOPIC_LOCATION, t, sc.location_fix(t, lat, lon, alt))
        row = self._row
        for name, v in signals.items():
            if name in row:
                row[name] = v
        for axis in REF_AXES:
            row[f"ref_{axis}"] = ref.get(axis)
        self._put(TOPIC_SIGNALS, t, {"t": t, **row})

    def _track_heading(self, signals: Mapping[str, float]) -> float:
        """Without a psi signal (the field robot) the heading is the direction of travel."""
        if "psi" in signals or "x" not in signals:
            return 0.0
        xy = (signals["x"], signals.get("y", 0.0))
        if self._last_xy is not None:
            dx, dy = xy[0] - self._last_xy[0], xy[1] - self._last_xy[1]
            if dx * dx + dy * dy > 1e-6:
                self._heading = math.atan2(dy, dx)
        self._last_xy = xy
        return self._heading

    def _reference_now(self, t: float) -> dict[str, float]:
        if self._tele_ref:
            return dict(self._ref)
        if self._reference is None:
            return {}
        k = round(t / self.period)
        if k < len(self._table):  # the sample instants, computed once at the start
            x, y, psi = self._table[k]
        else:
            x, y, psi = (float(v) for v in self._reference.at([t])[0][:3])
        return {"x": x, "y": y, "psi": psi}

    def _grow_path(self, t: float, ref: Mapping[str, float]) -> None:
        self._piece.append([ref.get("x", 0.0), ref.get("y", 0.0), ref.get("z", 0.0)])
        if t >= (self._pieces + 1) * PATH_PIECE_S and len(self._piece) > 1:
            self._put(TOPIC_SCENE, t, sc.scene_update([sc.line_entity(
                t, f"reference/{self._pieces}", self._piece, sc.PATH_COLOR)]))
            self._pieces += 1
            self._piece = self._piece[-1:]  # the next piece starts where this one ends

    def close(self) -> None:
        """Nothing of the log to close; the live server is stopped by its owner."""
