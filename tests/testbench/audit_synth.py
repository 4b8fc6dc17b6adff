"""Synthetic run logs with known truth, for the audit's tests and its benchmark.

A small seeded event simulation of one run: plant steps, ODOMETRY samples, a controller that
answers the newest sample with telemetry and a command, both link directions through a seeded
impairment (delay, jitter, loss, outages, reordering, duplication, bit flips), a failsafe, and
the records written with ``RunLogWriter`` in the run-log format the audit reads. Real MAVLink
frames (``hil.transports.mavlink.codec``), marked ``sample_t`` / ``answers`` as the MAVLink
plant port describes them (``legacy_format`` writes the log as runs did before those fields and
the run metadata's ``transport``); the truth is counted from what the impairment did, by frame
id.
"""

from __future__ import annotations

import base64
import heapq
import random
from dataclasses import dataclass, field
from pathlib import Path

from hil.transports.mavlink import codec as mc
from hil.transports.mavlink.plant_port import describe
from testbench.log import schemas as ls
from testbench.log.writer import RunLogWriter

LINK = "mav0"
SIGNALS = ("x", "y", "psi", "u", "v", "r")


@dataclass
class Impair:
    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0  # p of an extra delay (reorder_s) that lets later frames overtake
    reorder_s: float = 0.15
    corrupt: float = 0.0
    delay_s: float = 0.002
    jitter_s: float = 0.001
    outages: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class SynthConfig:
    duration: float = 60.0
    step: float = 0.005
    period: float = 0.1
    clock: str = "lockstep"
    rtf: float = 40.0  # wall = t / rtf (+ lateness in realtime)
    seed: int = 1
    compute_s: tuple[float, float] = (0.01, 0.03)  # controller delay, uniform
    to_controller: Impair = field(default_factory=Impair)
    to_plant: Impair = field(default_factory=Impair)
    impair_from: float = 1.0  # clean start, so the first seqs are seen
    failsafe_after: float = 0.0  # s without a command -> failsafe (0: never)
    p_overrun: float = 0.0
    flush_every_steps: int = 2000
    writer_chunk_size: int = 1 << 20
    legacy_format: bool = False  # no sample_t / answers / transport: a log of older runs


@dataclass
class DirTruth:
    offered: int = 0
    dropped: int = 0
    corrupted: int = 0  # delivered copies with flipped bits
    delivered: list[tuple[int, bool]] = field(default_factory=list)  # (frame_id, intact)

    def counts(self) -> dict[str, int]:
        """Lost / duplicated / reordered as a receiver could know them, by frame id."""
        intact = [fid for fid, ok in self.delivered if ok]
        if not intact:
            return {"lost": 0, "duplicated": 0, "reordered": 0, "corrupted": self.corrupted}
        lo, hi = min(intact), max(intact)
        seen: set[int] = set()
        dup = reord = 0
        newest = -1
        for fid in intact:
            if fid in seen:
                dup += 1
                continue
            seen.add(fid)
            if fid < newest:
                reord += 1
            newest = max(newest, fid)
        lost = sum(1 for fid in range(lo, hi + 1) if fid not in seen)
        return {"lost": lost, "duplicated": dup, "reordered": reord, "corrupted": self.corrupted}


@dataclass
class Truth:
    dirs: dict[str, DirTruth]
    samples: int = 0
    misses: int = 0
    late: int = 0
    never: int = 0
    commands: int = 0
    overruns: int = 0
    steps: int = 0
    failsafe_on: list[float] = field(default_factory=list)
    messages: int = 0


class _Sim:
    def __init__(self, cfg: SynthConfig, w: RunLogWriter) -> None:
        self.cfg, self.w = cfg, w
        self.rng = random.Random(cfg.seed)
        self.plant = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)
        self.ctrl = mc.MavlinkCodec(mc.PLANT_SYSTEM, mc.CONTROLLER_COMPONENT)
        self.ch = {t: w.channel(t, *ls.schema_for_topic(t)) for t in ls.STANDARD_TOPICS}
        for d in ls.DIRECTIONS:
            t = ls.link_topic(LINK, d)
            self.ch[t] = w.channel(t, *ls.schema_for_topic(t))
        self.imp = {"to_controller": cfg.to_controller, "to_plant": cfg.to_plant}
        self.frame_id = {d: 0 for d in ls.DIRECTIONS}
        self.truth = Truth({d: DirTruth() for d in ls.DIRECTIONS})
        self.heap: list[tuple[float, int, str, dict]] = []
        self.order = 0
        self.pending: dict[int, float] = {}  # usec -> sample t
        self.last_applied = -1
        self.last_answered = -1
        self.last_cmd_t = 0.0
        self.failsafe = False

    def wall(self, t: float) -> float:
        return t / self.cfg.rtf

    def write(self, topic: str, t: float, msg: dict, wall: float | None = None) -> None:
        wall = self.wall(t) if wall is None else wall
        self.w.write(self.ch[topic], t, msg, wall)
        self.truth.messages += 1

    # --- the link -----------------------------------------------------------------------
    def offer(self, direction: str, t: float, codec: mc.MavlinkCodec, msg) -> None:
        """One frame into a direction's impairment: fate decided now or at delivery."""
        frame = codec.encode(msg).data
        imp, rng, tr = self.imp[direction], self.rng, self.truth.dirs[direction]
        fid = self.frame_id[direction]
        self.frame_id[direction] += 1
        tr.offered += 1
        rec = {"link": LINK, "direction": direction, "msg_type": msg.get_type(),
               "msg_id": msg.get_msgId(), "seq": frame[4], "frame_id": fid, "copy": 0,
               "send_t": t, "send_wall_s": self.wall(t), "fields": mc.log_fields(msg)}
        if not self.cfg.legacy_format:  # what the recorder writes of the port's description
            meta = describe(msg)
            if meta.get("is_sample"):
                rec["sample_t"] = meta["sample_t"]
            if "answers" in meta:
                rec["answers"] = meta["answers"]
        active = t >= self.cfg.impair_from
        outage = active and any(a <= t < b for a, b in imp.outages)
        if outage or (active and rng.random() < imp.loss):
            tr.dropped += 1
            self.write(ls.link_topic(LINK, direction), t, {
                **rec, "fate": "dropped", "reason": "outage" if outage else "loss",
                "deliver_t": None, "deliver_wall_s": None,
                "raw": base64.b64encode(frame).decode()}, self.wall(t))
            return
        copies = 1 + (1 if active and rng.random() < imp.dup else 0)
        delay = imp.delay_s + rng.uniform(0, imp.jitter_s)
        if active and rng.random() < imp.reorder:
            delay += imp.reorder_s
        for c in range(copies):
            data, fate, reason = frame, "delivered" if c == 0 else "duplicated", None
            if active and rng.random() < imp.corrupt:
                data, fate = _flip(frame, rng), "corrupted"
                bits = sum(bin(a ^ b).count("1") for a, b in zip(data, frame, strict=True))
                reason = f"bits={bits}"
            at = t + delay + c * 0.0005
            self.order += 1
            heapq.heappush(self.heap, (at, self.order, direction, {
                **rec, "copy": c, "fate": fate, "reason": reason, "raw": data, "msg": msg}))

    def deliver_until(self, t: float) -> None:
        while self.heap and self.heap[0][0] <= t + 1e-12:
            at, _, direction, rec = heapq.heappop(self.heap)
            msg, data = rec.pop("msg"), rec.pop("raw")
            intact = rec["fate"] != "corrupted"
            tr = self.truth.dirs[direction]
            tr.corrupted += not intact
            tr.delivered.append((rec["frame_id"], intact))
            self.write(ls.link_topic(LINK, direction), at, {
                **rec, "deliver_t": at, "deliver_wall_s": self.wall(at),
                "raw": base64.b64encode(data).decode()}, self.wall(at))
            if intact and direction == "to_controller":
                self.controller(at, msg)
            elif intact:
                self.plant_receives(at, msg)

    # --- controller: answers the newest sample ------------------------------------------
    def controller(self, at: float, msg) -> None:
        if msg.get_type() != "ODOMETRY" or msg.time_usec <= self.last_answered:
            return
        self.last_answered = msg.time_usec
        sample_t = msg.time_usec * 1e-6
        solve = self.rng.uniform(*self.cfg.compute_s)
        ts = at + solve
        self._ctrl_msgs.append((ts, sample_t, solve))

    def plant_receives(self, at: float, msg) -> None:
        kind = msg.get_type()
        if kind == "NAMED_VALUE_FLOAT":
            name = msg.name.rstrip("\x00") if isinstance(msg.name, str) else msg.name.decode()
            self.write(ls.TOPIC_CONTROLLER_TELEMETRY, at, {
                "t": at, "sample_t": msg.time_boot_ms * 1e-3, "name": name.rstrip("\x00"),
                "value": msg.value})
        elif kind == "HIL_ACTUATOR_CONTROLS":
            self._cmds.append(msg.time_usec)

    # --- the run ------------------------------------------------------------------------
    def run(self) -> Truth:
        cfg = self.cfg
        every = int(round(cfg.period / cfg.step))
        n = int(round(cfg.duration / cfg.step))
        self._ctrl_msgs: list[tuple[float, float, float]] = []
        self._cmds: list[int] = []
        self.write(ls.TOPIC_PLANT_STATE, 0.0, {"t": 0.0, "signals": self.signals(0.0)})
        for k in range(n):
            t = k * cfg.step
            self.run_controller(t)
            self.deliver_until(t)
            self.apply(t)
            if k % every == 0:
                self.sample(t)
            t1 = (k + 1) * cfg.step
            self.write(ls.TOPIC_PLANT_STATE, t1, {"t": t1, "signals": self.signals(t1)})
            self.timing(k, t)
            if cfg.flush_every_steps and k % cfg.flush_every_steps == 0:
                self.w.flush()
        self.finish(n * cfg.step)
        return self.truth

    def run_controller(self, t: float) -> None:
        """Controller outputs whose compute time is over go onto the to_plant link."""
        keep = []
        for ts, sample_t, solve in self._ctrl_msgs:
            if ts > t:
                keep.append((ts, sample_t, solve))
                continue
            for name, value in (("solve_ms", solve * 1e3), ("status", 0.0), ("iters", 1.0)):
                self.offer("to_plant", ts, self.ctrl, mc.named_value(sample_t, name, value))
            self.offer("to_plant", ts, self.ctrl, mc.actuator_controls(sample_t, [0.1, -0.2]))
            if int(round(sample_t * 10)) % 10 == 0:
                self.offer("to_plant", ts, self.ctrl, mc.heartbeat("generic", True))
        self._ctrl_msgs = keep

    def apply(self, t: float) -> None:
        for usec in self._cmds:
            if usec not in self.pending or usec <= self.last_applied:
                continue
            sample_t = self.pending.pop(usec)
            for old in [u for u in self.pending if u < usec]:
                self.pending.pop(old)
                self.truth.never += 1
            self.last_applied = usec
            self.truth.commands += 1
            if t - sample_t > self.cfg.period + 1e-6:
                self.truth.late += 1
            self.last_cmd_t = t
            self.write(ls.TOPIC_PLANT_INPUTS, t, {
                "t": t, "sample_t": sample_t, "signals": {"tau_u": 0.15, "tau_r": -0.4},
                "latency_wall_ms": (self.wall(t) - self.wall(sample_t)) * 1e3})
            if self.failsafe:
                self.failsafe = False
                self.event(t, "failsafe_off")
        self._cmds = []
        fs = self.cfg.failsafe_after
        if fs and not self.failsafe and t - self.last_cmd_t > fs:
            self.failsafe = True
            self.truth.failsafe_on.append(t)
            self.event(t, "failsafe_on")

    def sample(self, t: float) -> None:
        if self.failsafe:
            self.write(ls.TOPIC_PLANT_INPUTS, t, {
                "t": t, "sample_t": t, "signals": {"tau_u": 0.0, "tau_r": 0.0},
                "latency_wall_ms": 0.0, "source": "failsafe"})
        if int(round(t * 1e6)) % 1_000_000 == 0:
            self.offer("to_controller", t, self.plant, mc.heartbeat("generic"))
        usec = mc.usec(t)
        self.pending[usec] = t
        self.truth.samples += 1
        self.offer("to_controller", t, self.plant, mc.odometry(t, self.signals(t)))

    def timing(self, k: int, t: float) -> None:
        rt = self.cfg.clock == "realtime"
        overrun = rt and self.rng.random() < self.cfg.p_overrun
        self.truth.overruns += overrun
        self.truth.steps += 1
        late = self.rng.expovariate(10.0) if rt else 0.0
        self.write(ls.TOPIC_STEP_TIMING, t, {
            "k": k, "t": t, "step_wall_ms": 0.2 + (6.0 if overrun else 0.0), "overrun": overrun,
            "lateness_ms": late})

    def event(self, t: float, kind: str, **details) -> None:
        self.write(ls.TOPIC_EVENTS, t, ls.event_message(t, ls.LOG_WARNING, kind, "synth", kind,
                                                        details, wall_s=self.wall(t)))

    def signals(self, t: float) -> dict[str, float]:
        return {s: 0.01 * i * t for i, s in enumerate(SIGNALS)}

    def finish(self, t_end: float) -> None:
        """Samples never answered count as misses if the run went on a period after them."""
        for st in self.pending.values():
            if st + self.cfg.period < t_end - 1e-6:
                self.truth.never += 1
        self.truth.misses = self.truth.late + self.truth.never


def _flip(frame: bytes, rng: random.Random) -> bytes:
    b = bytearray(frame)
    for _ in range(rng.randint(1, 3)):
        i = rng.randrange(len(b) * 8)
        b[i // 8] ^= 1 << (i % 8)
    return bytes(b)


def write_log(path: Path, cfg: SynthConfig, scenario_toml: str = "",
              closed: bool = True) -> Truth:
    """Write a synthetic run log; ``closed=False`` leaves it like a killed run (no footer)."""
    w = RunLogWriter(path, flush_period_s=3600.0, background_flush=False,
                     chunk_size=cfg.writer_chunk_size)
    run = {"scenario": "synthetic", "seed": cfg.seed, "clock": cfg.clock,
           "controller_period": cfg.period, "plant_step": cfg.step, "fmu": "none"}
    if not cfg.legacy_format:
        run["transport"] = "mavlink"
    w.metadata(ls.METADATA_RUN, run)
    if scenario_toml:
        w.attach(ls.ATTACHMENT_SCENARIO, scenario_toml.encode(), "application/toml")
    truth = _Sim(cfg, w).run()
    if closed:
        w.close()
    else:
        w.flush()
        w._file.close()  # noqa: SLF001 - simulate a kill: no summary, no footer
    return truth
