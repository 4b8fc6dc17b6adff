"""The CAN audit detector: what the receivers of one bus direction can tell from the log.

Why in the transport: only CAN knows its frames through the run's DBC (attached to the log)
and which messages carry a per-period ``Counter``, so the audit (``testbench/audit``) gets
link quality from here without importing cantools.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, cast

import cantools

from hil.seq_audit import LinkEvents, SeqStream

if TYPE_CHECKING:
    from cantools.database import Database


def load_dbc(attachments: dict[str, bytes]) -> Database | None:
    """The DBC a CAN run attached to its log (``*.dbc``), loaded; None if there is none."""
    for name, data in attachments.items():
        if name.endswith(".dbc"):
            db = cantools.database.load_string(data.decode(errors="replace"),
                                               database_format="dbc", strict=False)
            return db if isinstance(db, cantools.database.can.Database) else None
    return None


class CanDetector:
    """What the receivers of one CAN direction can tell: the bus's CRC verdict on each frame
    (a corrupted frame never reaches software; the record says `rx_ok` false) and the 8-bit
    `Counter` of every message that sends one per period (SYNC, the commands, telemetry,
    reference, heartbeats), decoded from the delivered bytes with the run's DBC. Status
    frames echo the last command's counter, so they carry no sequence and are not counted.
    A frame the receiving node took but ignored says why in the record (`ignored`: a
    set-point that was stale, out of order or echoed no SYNC the plant had sent); those are
    counted by reason, and still count as delivered for the sequence streams."""

    def __init__(self, dbc: Database | None) -> None:
        self.db = dbc  # None: a log without its DBC; every intact frame is undecodable
        self.streams: dict[int, SeqStream] = {}
        self.names: dict[int, str] = {}
        self.events = LinkEvents()
        self.received = self.corrupted = self.undecodable = 0
        self.ignored: dict[str, int] = {}

    def feed(self, t: float, raw: bytes, record: dict | None = None) -> float | None:
        """One delivered frame; returns the sample time of an intact SYNC."""
        self.received += 1
        record = record or {}
        if record.get("rx_ok") is False:
            self.corrupted += 1
            self.events.add("corrupted", t, 1)
            return None
        why = record.get("ignored")
        if why:
            self.ignored[str(why)] = self.ignored.get(str(why), 0) + 1
            self.events.add("ignored", t, 1)
        if self.db is None:
            self.undecodable += 1
            return None
        try:
            msg = self.db.get_message_by_frame_id(int(record.get("msg_id", -1)))
            sig = cast(dict[str, float], msg.decode(raw, decode_choices=False))
        except (KeyError, ValueError, TypeError, IndexError):
            self.undecodable += 1
            return None
        if "Counter" in sig and not msg.name.endswith("_STATUS"):
            st = self.streams.get(msg.frame_id)
            if st is None:
                st = self.streams[msg.frame_id] = SeqStream()
                self.names[msg.frame_id] = msg.name
            st.see(int(sig["Counter"]) % 256, t, self.events)
        return float(sig["SimTime"]) if msg.name == "SYNC" and "SimTime" in sig else None

    def syncs(self) -> int:
        """Intact SYNC frames received (what the controller had to answer)."""
        return sum(s.valid - s.duplicated for i, s in self.streams.items()
                   if self.names[i] == "SYNC")

    def report(self, expected_answers: int | None = None) -> dict[str, Any]:
        """With `expected_answers` (the SYNCs the controller received), a stream whose
        counter echoes SYNC has lost what it lacks of that count; its own gaps are the
        other direction's losses, not this one's."""
        streams = {self.names[i]: s.report() for i, s in self.streams.items()}
        if expected_answers is not None:
            for name, r in streams.items():
                if not name.endswith("_HEARTBEAT"):
                    r["lost"] = max(0, expected_answers - (r["valid"] - r["duplicated"]))
        tot = {k: sum(r[k] for r in streams.values())
               for k in ("valid", "lost", "duplicated", "reordered")}
        denom = tot["valid"] - tot["duplicated"] + tot["lost"]
        return {"received": self.received, "corrupted": self.corrupted, **tot,
                "dropped_est": tot["lost"],
                "loss_ratio": tot["lost"] / denom if denom > 0 else None,
                "receiver_errors": self.corrupted + self.undecodable,
                "ignored": dict(sorted(self.ignored.items())), "streams": streams}

    def report_against(self, samples: Any) -> dict[str, Any]:
        """The report of the answering direction (to_plant), judged against the detector of
        the direction that carried the samples: command counters echo SYNC, so what the
        controller lacks of the SYNCs it received is lost here."""
        return self.report(samples.syncs() if isinstance(samples, CanDetector) else None)

    @staticmethod
    def legacy_sample_t(record: dict) -> float | None:
        """The sample a link record marks, for logs written before records carried
        ``sample_t``: SYNC's ``SimTime`` (s). Not used on newer logs."""
        sim_time = (record.get("fields") or {}).get("SimTime")
        if record.get("msg_type") == "SYNC" and isinstance(sim_time, int | float):
            return float(sim_time)
        return None
