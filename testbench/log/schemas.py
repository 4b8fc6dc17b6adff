"""Topic names and JSON Schemas of the run log (MCAP), shared by the writer side and the audit.

One place for these so the run orchestration that writes a log and the audit that reads it
cannot drift apart. Every schema is a JSON Schema (draft 2020-12) dict; messages are JSON.
Common to every hilbench message: ``t`` is simulation time in seconds (the MCAP ``log_time``
is the same instant in ns) and ``wall_s`` is wall-clock seconds since the run started (the
MCAP ``publish_time`` is the same instant as Unix ns). Schemas allow extra properties so a
producer can add fields without breaking older readers.

Topics
------
``/plant/state``            hilbench.PlantState         plant outputs each sample
``/plant/inputs``           hilbench.PlantInputs        inputs applied to the plant
``/plant/applied``          hilbench.PlantInputs        the FMU inputs after actuator faults,
                                                        each step; only in runs whose actuator
                                                        faults change an input
``/link/<link>/<direction>`` hilbench.LinkFrame         every frame with its fate; one topic per
                                                        link and direction (``link_topic``), so
                                                        a per-channel audit is a topic filter;
                                                        ``link`` and ``direction`` are also
                                                        fields, so a reader of all links
                                                        (prefix ``/link/``) needs no parsing
``/controller/telemetry``   hilbench.ControllerTelemetry one named scalar per message
``/timing/step``            hilbench.StepTiming         one per loop step
``/events``                 foxglove.Log                fault and run events (Foxglove's Log
                                                        panel shows them), with the hilbench
                                                        fields ``kind``, ``t``, ``wall_s``,
                                                        ``details``

Metadata record ``hilbench.run`` carries run info (seed, clock, versions; str -> str).
Attachments: ``scenario.toml``, ``modelDescription.xml``, later the DBC (``*.dbc``).
"""

from __future__ import annotations

from typing import Any

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"

TOPIC_PLANT_STATE = "/plant/state"
TOPIC_PLANT_INPUTS = "/plant/inputs"
TOPIC_PLANT_APPLIED = "/plant/applied"  # created on first use: not in STANDARD_TOPICS
TOPIC_CONTROLLER_TELEMETRY = "/controller/telemetry"
TOPIC_STEP_TIMING = "/timing/step"
TOPIC_EVENTS = "/events"
LINK_TOPIC_PREFIX = "/link/"

SCHEMA_PLANT_STATE = "hilbench.PlantState"
SCHEMA_PLANT_INPUTS = "hilbench.PlantInputs"
SCHEMA_LINK_FRAME = "hilbench.LinkFrame"
SCHEMA_CONTROLLER_TELEMETRY = "hilbench.ControllerTelemetry"
SCHEMA_STEP_TIMING = "hilbench.StepTiming"
SCHEMA_EVENT = "foxglove.Log"

METADATA_RUN = "hilbench.run"
ATTACHMENT_SCENARIO = "scenario.toml"
ATTACHMENT_MODEL_DESCRIPTION = "modelDescription.xml"

DIRECTIONS = ("to_controller", "to_plant")
FATES = ("sent", "delivered", "dropped", "duplicated", "corrupted", "rejected")

# foxglove.Log levels (integers in Foxglove's JSON encoding)
LOG_UNKNOWN, LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR, LOG_FATAL = range(6)

_NUMBER_OR_NULL = {"type": ["number", "null"], "description": "null when not finite"}
_T = {"type": "number", "description": "simulation time, s"}
_WALL_S = {"type": "number", "description": "wall-clock time since run start, s"}


def _object(
    title: str, description: str, properties: dict[str, Any], required: list[str]
) -> dict[str, Any]:
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
    }


def _signals_schema(title: str, description: str) -> dict[str, Any]:
    return _object(
        title,
        description,
        {
            "t": _T,
            "wall_s": _WALL_S,
            "signals": {
                "type": "object",
                "description": "signal name (binding) -> value in the signal's unit",
                "additionalProperties": _NUMBER_OR_NULL,
            },
        },
        ["t", "wall_s", "signals"],
    )


def plant_state_schema() -> dict[str, Any]:
    """Plant outputs at one sample (binding signal names)."""
    return _signals_schema(SCHEMA_PLANT_STATE, "Plant outputs at one sample")


def plant_inputs_schema() -> dict[str, Any]:
    """Inputs applied to the plant at one sample (after scale and limits)."""
    return _signals_schema(SCHEMA_PLANT_INPUTS, "Inputs applied to the plant at one sample")


def link_frame_schema() -> dict[str, Any]:
    """One frame on a link and what the impairment layer did with it."""
    return _object(
        SCHEMA_LINK_FRAME,
        "One frame on a link with its fate; times in s",
        {
            "link": {"type": "string", "description": "link name from the scenario"},
            "direction": {"enum": list(DIRECTIONS)},
            "msg_type": {"type": "string", "description": "e.g. MAVLink message name"},
            "msg_id": {"type": "integer"},
            "seq": {"type": "integer", "description": "transport sequence number"},
            "fate": {"enum": list(FATES)},
            "send_t": _T,
            "deliver_t": {"type": ["number", "null"], "description": "sim s; null if never"},
            "send_wall_s": _WALL_S,
            "deliver_wall_s": {"type": ["number", "null"], "description": "null if never"},
            "raw": {
                "type": "string",
                "contentEncoding": "base64",
                "description": "frame bytes, base64",
            },
            "fields": {"type": "object", "description": "decoded fields"},
            "sample_t": {"type": "number",
                         "description": "on a frame that marks a sample (the one the "
                                        "controller answers): its sim time, s"},
            "answers": {"type": "number",
                        "description": "on a command frame: sim time of the sample it "
                                       "answers, s"},
            "rx_ok": {"type": "boolean",
                      "description": "to_plant: the plant's decoder accepted the copy"},
            "ignored": {"type": "string",
                        "description": "to_plant: the receiving node took the copy but "
                                       "ignored it, and why (CAN set-points: stale, "
                                       "out_of_order, unmatched)"},
            "wall_s": _WALL_S,
        },
        ["link", "direction", "msg_type", "msg_id", "seq", "fate", "send_t", "send_wall_s"],
    )


def controller_telemetry_schema() -> dict[str, Any]:
    """One named scalar reported by the controller (solve time, cost, status...)."""
    return _object(
        SCHEMA_CONTROLLER_TELEMETRY,
        "One named scalar reported by the controller",
        {
            "t": {"type": "number", "description": "sim time the bench received it, s"},
            "sample_t": {"type": "number", "description": "sim time of the sample it used, s"},
            "name": {"type": "string"},
            "value": _NUMBER_OR_NULL,
            "wall_s": _WALL_S,
        },
        ["t", "sample_t", "name", "value"],
    )


def step_timing_schema() -> dict[str, Any]:
    """Timing of one loop step, for the deadline/jitter audit."""
    return _object(
        SCHEMA_STEP_TIMING,
        "Timing of one loop step",
        {
            "k": {"type": "integer", "minimum": 0, "description": "step index"},
            "t": _T,
            "wall_s": _WALL_S,
            "step_wall_ms": {"type": "number", "description": "wall time the step took"},
            "overrun": {"type": "boolean", "description": "step missed its deadline"},
            "lateness_ms": {"type": "number", "description": "start minus scheduled start"},
        },
        ["k", "t", "wall_s", "step_wall_ms", "overrun", "lateness_ms"],
    )


def event_schema() -> dict[str, Any]:
    """foxglove.Log shape plus hilbench fields, for fault and run events."""
    return _object(
        SCHEMA_EVENT,
        "A fault or run event (foxglove.Log plus hilbench kind/t/wall_s/details)",
        {
            "timestamp": {
                "type": "object",
                "description": "simulation time",
                "properties": {
                    "sec": {"type": "integer", "minimum": 0},
                    "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
                },
                "required": ["sec", "nsec"],
            },
            "level": {
                "type": "integer",
                "description": "0 UNKNOWN, 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL",
                "minimum": LOG_UNKNOWN,
                "maximum": LOG_FATAL,
            },
            "message": {"type": "string"},
            "name": {"type": "string", "description": "source, e.g. link or fault name"},
            "file": {"type": "string"},
            "line": {"type": "integer", "minimum": 0},
            "kind": {"type": "string", "description": "e.g. fault_start, fault_end, abort"},
            "t": _T,
            "wall_s": _WALL_S,
            "details": {"type": "object"},
        },
        ["timestamp", "level", "message", "name", "file", "line"],
    )


def event_message(
    t: float,
    level: int,
    message: str,
    name: str,
    kind: str,
    details: dict[str, Any] | None = None,
    wall_s: float | None = None,
    file: str = "",
    line: int = 0,
) -> dict[str, Any]:
    """Build an ``/events`` message so every producer fills foxglove.Log the same way."""
    ns = max(0, round(t * 1e9))
    msg: dict[str, Any] = {
        "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
        "level": level,
        "message": message,
        "name": name,
        "file": file,
        "line": line,
        "kind": kind,
        "t": t,
        "details": details or {},
    }
    if wall_s is not None:
        msg["wall_s"] = wall_s
    return msg


def link_topic(link: str, direction: str) -> str:
    """Topic of one link direction, e.g. ``/link/mav0/to_plant``."""
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}")
    if not link or "/" in link:
        raise ValueError(f"link name must be non-empty and without '/', got {link!r}")
    return f"{LINK_TOPIC_PREFIX}{link}/{direction}"


def parse_link_topic(topic: str) -> tuple[str, str] | None:
    """(link, direction) of a link topic, or None if the topic is not one."""
    if not topic.startswith(LINK_TOPIC_PREFIX):
        return None
    parts = topic[len(LINK_TOPIC_PREFIX) :].split("/")
    if len(parts) != 2 or parts[1] not in DIRECTIONS or not parts[0]:
        return None
    return parts[0], parts[1]


# Fixed topics -> (schema name, schema); link topics use SCHEMA_LINK_FRAME / link_frame_schema.
STANDARD_TOPICS: dict[str, tuple[str, Any]] = {
    TOPIC_PLANT_STATE: (SCHEMA_PLANT_STATE, plant_state_schema),
    TOPIC_PLANT_INPUTS: (SCHEMA_PLANT_INPUTS, plant_inputs_schema),
    TOPIC_CONTROLLER_TELEMETRY: (SCHEMA_CONTROLLER_TELEMETRY, controller_telemetry_schema),
    TOPIC_STEP_TIMING: (SCHEMA_STEP_TIMING, step_timing_schema),
    TOPIC_EVENTS: (SCHEMA_EVENT, event_schema),
}


def schema_for_topic(topic: str) -> tuple[str, dict[str, Any]]:
    """(schema name, schema) of a standard topic, including link topics."""
    if topic in STANDARD_TOPICS:
        name, fn = STANDARD_TOPICS[topic]
        return name, fn()
    if parse_link_topic(topic) is not None:
        return SCHEMA_LINK_FRAME, link_frame_schema()
    raise KeyError(f"not a standard hilbench topic: {topic!r}")
