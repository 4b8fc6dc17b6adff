"""A killed run's log made whole again: every record up to the last valid chunk, rewritten as
an indexed MCAP file (what the Go tool's `mcap recover` does), the original bytes kept.

Why: a plant worker that dies (segfault, SIGKILL) leaves `log.mcap` without its summary, so
seeking readers (Foxglove, `mcap.reader.make_reader`) refuse it although its complete chunks
are intact. The tolerant walk (`testbench.log.walker`) reads those chunks; the mcap library's
Writer writes them again, with chunk and message indexes, statistics and a summary. Nothing is
lost: the file as the worker left it stays beside the new one as `log.mcap.damaged`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Attachment, Channel, Header, Metadata, Schema
from mcap.writer import CompressionType, Writer

from testbench.log.reader import scan_log
from testbench.log.walker import ReadSummary, _Walker

DAMAGED_SUFFIX = ".damaged"


@dataclass
class Recovery:
    """What `recover_log` did: `recovered` False means the log was whole already."""

    path: str
    recovered: bool = False
    damaged_path: str = ""
    messages: int = 0
    attachments: int = 0
    metadata: int = 0
    chunks_read: int = 0
    last_log_time_s: float | None = None
    notes: list[str] = field(default_factory=list)  # what the walk had to skip

    def as_dict(self) -> dict:
        return {"path": self.path, "recovered": self.recovered,
                "damaged_path": self.damaged_path, "messages": self.messages,
                "attachments": self.attachments, "metadata": self.metadata,
                "chunks_read": self.chunks_read, "last_log_time_s": self.last_log_time_s,
                "notes": self.notes}


def needs_recovery(path: Path) -> bool:
    """A log that is missing its footer or has damage a tolerant read had to skip."""
    s = scan_log(path)
    return not (s.closed and not s.skipped)


def recover_log(path: Path | str) -> Recovery:
    """Rewrite `path` as an indexed MCAP file of everything readable in it; the original goes
    to `<path>.damaged`. A whole log is left alone. Raises OSError if it cannot be written
    (the original is then untouched)."""
    path = Path(path)
    report = Recovery(str(path))
    if not path.exists() or not needs_recovery(path):
        return report
    tmp = path.with_name(path.name + ".recovering")
    try:
        with open(path, "rb") as src, open(tmp, "wb") as dst:
            _copy(src, dst, os.fstat(src.fileno()).st_size, report)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    damaged = path.with_name(path.name + DAMAGED_SUFFIX)
    os.replace(path, damaged)
    os.replace(tmp, path)
    report.recovered, report.damaged_path = True, str(damaged)
    return report


def _copy(src, dst, size: int, report: Recovery) -> None:
    """Every schema, channel, message, attachment and metadata record, in file order."""
    summary = ReadSummary(path=report.path)
    walker = _Walker(src, size, summary)
    copier = _Copier(Writer(dst, compression=CompressionType.ZSTD), report)
    for rec in walker.records():
        copier.add(rec)
    walker.finish()
    copier.finish()
    report.chunks_read = summary.chunks
    report.notes = list(summary.skipped)
    if copier.unknown:
        report.notes.append(f"{copier.unknown} messages without a readable channel left out")


class _Copier:
    """One record at a time into the new file, with schema and channel ids renumbered."""

    def __init__(self, out: Writer, report: Recovery) -> None:
        self.out, self.report = out, report
        self.schemas: dict[int, int] = {0: 0}  # old id -> new id
        self.channels: dict[int, int] = {}
        self.started = False
        self.unknown = 0

    def add(self, rec: object) -> None:
        if not self.started:  # the first record is the Header when the file has one
            self._start(rec if isinstance(rec, Header) else None)
        if type(rec) is tuple:
            self._message(rec)
        elif isinstance(rec, Schema):
            if rec.id not in self.schemas:
                self.schemas[rec.id] = self.out.register_schema(rec.name, rec.encoding,
                                                                rec.data)
        elif isinstance(rec, Channel):
            if rec.id not in self.channels and rec.schema_id in self.schemas:
                self.channels[rec.id] = self.out.register_channel(
                    rec.topic, rec.message_encoding, self.schemas[rec.schema_id],
                    dict(rec.metadata))
        elif isinstance(rec, Attachment):
            self.out.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type,
                                    rec.data)
            self.report.attachments += 1
        elif isinstance(rec, Metadata):
            self.out.add_metadata(rec.name, dict(rec.metadata))
            self.report.metadata += 1

    def _start(self, header: Header | None) -> None:
        self.out.start(profile=header.profile if header else "",
                       library=header.library if header else "hilbench recover")
        self.started = True

    def _message(self, rec: tuple) -> None:
        cid, seq, log_t, pub_t, data = rec
        new = self.channels.get(cid)
        if new is None:
            self.unknown += 1
            return
        self.out.add_message(new, log_t, data, pub_t, seq)
        self.report.messages += 1
        self.report.last_log_time_s = log_t / 1e9

    def finish(self) -> None:
        if not self.started:
            self._start(None)
        self.out.finish()
