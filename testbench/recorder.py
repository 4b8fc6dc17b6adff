"""What the loop tells the log, in the log's own terms (topics and schemas of log_schemas)."""

from __future__ import annotations

import base64
import time

from hil.plant_port import FrameEvent
from testbench import log_schemas as ls
from testbench.log_writer import RunLogWriter


class Recorder:
    """Thin adapter: one method per kind of record, each one MCAP message."""

    def __init__(self, writer: RunLogWriter, link_name: str, wall_t0: float) -> None:
        self.w = writer
        self.link = link_name
        self.wall_t0 = wall_t0
        self._ch = {topic: writer.channel(topic, name, fn())
                    for topic, (name, fn) in ls.STANDARD_TOPICS.items()}
        for direction in ls.DIRECTIONS:
            topic = ls.link_topic(link_name, direction)
            self._ch[topic] = writer.channel(topic, ls.SCHEMA_LINK_FRAME, ls.link_frame_schema())

    def _wall(self) -> float:
        return time.monotonic() - self.wall_t0

    def state(self, t: float, signals: dict[str, float]) -> None:
        self.w.write(self._ch[ls.TOPIC_PLANT_STATE], t, {"t": t, "signals": signals})

    def inputs(self, t: float, sample_t: float, signals: dict[str, float],
               latency_wall_ms: float) -> None:
        self.w.write(self._ch[ls.TOPIC_PLANT_INPUTS], t,
                     {"t": t, "sample_t": sample_t, "signals": signals,
                      "latency_wall_ms": latency_wall_ms})

    def frame(self, ev: FrameEvent) -> None:
        """A frame the plant side sent or received. Without an impairment layer a frame is
        delivered when the bench reads it, so its send and delivery times are the same."""
        wall = ev.wall - self.wall_t0
        sent = ev.direction == "to_controller"
        msg = {"link": self.link, "direction": ev.direction, "msg_type": ev.msg_type,
               "msg_id": ev.msg_id, "seq": ev.seq, "fate": "sent" if sent else "delivered",
               "send_t": ev.sim_t, "deliver_t": None if sent else ev.sim_t,
               "send_wall_s": wall, "deliver_wall_s": None if sent else wall,
               "raw": base64.b64encode(ev.raw).decode(), "fields": ev.fields}
        self.w.write(self._ch[ls.link_topic(self.link, ev.direction)], ev.sim_t, msg, wall)

    def telemetry(self, t: float, sample_t: float, name: str, value: float) -> None:
        self.w.write(self._ch[ls.TOPIC_CONTROLLER_TELEMETRY], t,
                     {"t": t, "sample_t": sample_t, "name": name, "value": value})

    def step(self, k: int, t: float, step_wall_ms: float, overrun: bool,
             lateness_ms: float) -> None:
        self.w.write(self._ch[ls.TOPIC_STEP_TIMING], t,
                     {"k": k, "t": t, "step_wall_ms": step_wall_ms, "overrun": overrun,
                      "lateness_ms": lateness_ms})

    def event(self, t: float, kind: str, message: str, level: int = ls.LOG_WARNING,
              **details) -> None:
        self.w.write(self._ch[ls.TOPIC_EVENTS], t,
                     ls.event_message(t, level, message, "testbench", kind, details,
                                      wall_s=self._wall()))
