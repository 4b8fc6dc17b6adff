"""`hilbench export`'s work: check the request against the log, then write the files.

Tables (`parquet`, `csv`): one file per topic, named after it (`/plant/state` ->
`plant.state.parquet`), rows and columns as `testbench.export.tables` says. Frames (`tlog`,
`asc`, `blf`): one file of the link topics' frames (`log.tlog`), written by the run's
transport (`hil.transports.export`). A damaged log exports what is intact; the report lists
what the reader skipped. A request the log cannot satisfy (unknown format or topic, a format
the run's transport does not write) is an `ExportError`: one line with the closest names.
"""

from __future__ import annotations

import difflib
import fnmatch
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from hil.errors import HilError
from hil.transports import names as transport_names
from hil.transports.export import formats as transport_formats
from testbench.log import schemas as ls
from testbench.log.reader import MAGIC, ReadSummary, scan_log

TABLE_FORMATS = ("parquet", "csv")
FRAME_FORMATS = ("tlog", "asc", "blf")
FORMATS = TABLE_FORMATS + FRAME_FORMATS


class ExportError(HilError):
    """The export cannot be done as asked: one line, exit code 2."""


@dataclass
class Exported:
    """What an export wrote and what it could not read."""

    files: list[tuple[Path, int, str]] = field(default_factory=list)  # path, rows, what
    left_out: dict[str, int] = field(default_factory=dict)  # frame fate -> copies left out
    summary: ReadSummary = field(default_factory=ReadSummary)

    @property
    def notes(self) -> list[str]:
        s = self.summary
        out = []
        if s.truncated:
            out.append(f"the log is truncated ({s.file_size} bytes, no footer): "
                       "exported what was intact")
        out += [f"skipped: {n}" for n in s.skipped]
        return out


def closest(value: str, options: Iterable[str]) -> str:
    """`; did you mean X?` (or nothing) for an unknown name."""
    hint = difflib.get_close_matches(value, list(options), n=3, cutoff=0.5)
    return f"; did you mean {' or '.join(hint)}?" if hint else ""


def check_log(path: Path) -> None:
    if not path.is_file():
        raise ExportError(f"export: {path}: no such file")
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise ExportError(f"export: {path} is not an MCAP log (no MCAP magic at its start)")


def check_format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise ExportError(f"export --to {fmt}: expected one of {', '.join(FORMATS)}"
                          + closest(fmt, FORMATS))
    return fmt


def select_topics(patterns: Sequence[str] | None, available: Sequence[str],
                  default: Sequence[str], what: str = "topic") -> list[str]:
    """The topics named (exact names or shell patterns such as `/link/*`); every pattern
    must match one of `available`."""
    if not patterns:
        return list(default)
    chosen: list[str] = []
    for p in patterns:
        hit = [t for t in available if fnmatch.fnmatchcase(t, p)]
        if not hit:
            raise ExportError(f"export --topics {p}: no such {what} in this log"
                              + closest(p, available)
                              + f" ({what}s: {', '.join(available) or 'none'})")
        chosen += [t for t in hit if t not in chosen]
    return chosen


def file_name(topic: str, suffix: str) -> str:
    """`/link/mav0/to_plant` -> `link.mav0.to_plant.<suffix>`."""
    stem = re.sub(r"[^A-Za-z0-9._-]", "_", topic.strip("/").replace("/", ".")) or "topic"
    return f"{stem}.{suffix}"


def _transport(s: ReadSummary, fmt: str) -> str:
    """The run's transport (the log's run metadata); for a log that lost it, the one
    transport that writes `fmt`."""
    name = (s.metadata.get(ls.METADATA_RUN) or {}).get("transport", "")
    if name:
        return name
    offer = [t for t in transport_names() if fmt in transport_formats(t)]
    if len(offer) == 1:
        return offer[0]
    raise ExportError(f"export --to {fmt}: the log names no transport (metadata lost)")


def export_log(log: Path, fmt: str, topics: Sequence[str] | None = None,
               out: Path | None = None, fates: Sequence[str] | None = None) -> Exported:
    """Export `log` as `fmt` into `out` (default: `export/` beside the log)."""
    check_log(log)
    check_format(fmt)
    scan = scan_log(log)
    available = sorted(scan.message_counts)
    out = out if out is not None else log.parent / "export"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"export --out {out}: cannot create the folder ({exc})") from exc
    done = Exported()
    if fmt in TABLE_FORMATS:
        _tables(log, fmt, select_topics(topics, available, available), out, done,
                scan.metadata.get(ls.METADATA_RUN) or {})
    else:
        _frames(log, fmt, scan, topics, out, done, fates)
    return done


def _tables(log: Path, fmt: str, topics: list[str], out: Path, done: Exported,
            run: dict[str, str]) -> None:
    from testbench.export.tables import for_csv, iter_topics, read_tables

    tables = read_tables(log, topics, summary=done.summary)
    for topic, table in iter_topics(tables):
        path = out / file_name(topic, fmt)
        try:
            if fmt == "parquet":  # where the table came from, in the file's own metadata
                import pyarrow.parquet as pq

                meta = {"hilbench.topic": topic, "hilbench.log": str(log.resolve()),
                        "hilbench.schema": done.summary.channels.get(topic, ""),
                        **{f"hilbench.run.{k}": str(v) for k, v in run.items()}}
                pq.write_table(table.replace_schema_metadata(meta), path)
            else:
                import pyarrow.csv as pcsv

                pcsv.write_csv(for_csv(table), path)
        except OSError as exc:
            raise ExportError(f"export: cannot write {path} ({exc})") from exc
        done.files.append((path, table.num_rows, f"{table.num_columns} columns"))


def _frames(log: Path, fmt: str, scan: ReadSummary, topics: Sequence[str] | None, out: Path,
            done: Exported, fates: Sequence[str] | None) -> None:
    from testbench.export.frames import RECEIVED, link_frames

    transport = _transport(scan, fmt)
    writers = transport_formats(transport)
    if fmt not in writers:
        offer = ", ".join(writers) or "none"
        raise ExportError(f"export --to {fmt}: this is a {transport} run; its transport "
                          f"writes {offer} (tables: {', '.join(TABLE_FORMATS)})")
    links = sorted(t for t in scan.message_counts if ls.parse_link_topic(t))
    chosen = select_topics(topics, links, links, "link topic")
    for f in fates or ():
        if f not in ls.FATES:
            raise ExportError(f"export --fates {f}: expected one of {', '.join(ls.FATES)}"
                              + closest(f, ls.FATES))
    frames, done.left_out = link_frames(log, chosen, fates or RECEIVED, done.summary)
    path = out / f"{log.stem}.{fmt}"
    try:
        n = writers[fmt](frames, path)
    except OSError as exc:
        raise ExportError(f"export: cannot write {path} ({exc})") from exc
    done.files.append((path, n, f"frames of {', '.join(chosen)}"))
