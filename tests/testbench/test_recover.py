"""Recovering a killed or damaged run log: an indexed MCAP file of every valid record, in the
same order, the original kept beside it; a whole log is left alone."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from testbench.log.reader import read_attachments, read_log, scan_log
from testbench.log.recover import needs_recovery, recover_log

from .test_log import MODEL_DESCRIPTION, SCENARIO, _as_pairs, _chunk_layout, write_sample_log


def _indexed(path: Path) -> list[tuple[str, bytes]]:
    """Messages through the mcap library's seeking (summary-indexed) reader."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        return [(ch.topic, msg.data) for _, ch, msg in reader.iter_messages(log_time_order=False)]


@pytest.fixture
def log(tmp_path: Path) -> tuple[Path, list]:
    path = tmp_path / "log.mcap"
    return path, write_sample_log(path)


def test_a_whole_log_is_left_alone(log) -> None:
    path, _ = log
    before = path.read_bytes()
    assert not needs_recovery(path)
    report = recover_log(path)
    assert not report.recovered and path.read_bytes() == before
    assert not path.with_name("log.mcap.damaged").exists()


@pytest.mark.parametrize("where", ["mid_chunk", "after_chunk", "in_summary"])
def test_a_cut_log_is_recovered_to_its_last_complete_chunk(log, where: str) -> None:
    path, written = log
    data = path.read_bytes()
    layout = _chunk_layout(path)
    start, end, _ = layout[2]
    cut = {"mid_chunk": (start + end) // 2, "after_chunk": end,
           "in_summary": len(data) - 40}[where]
    path.write_bytes(data[:cut])
    kept = list(read_log(path))
    report = recover_log(path)
    assert report.recovered and report.messages == len(kept) > 0
    damaged = Path(report.damaged_path)
    assert damaged.read_bytes() == data[:cut]  # nothing lost: the original bytes
    summary = scan_log(path)
    assert summary.closed and not summary.skipped
    assert _as_pairs(read_log(path)) == _as_pairs(kept) == written[: len(kept)]
    assert len(_indexed(path)) == len(kept)
    assert read_attachments(path) == {"scenario.toml": SCENARIO,
                                      "modelDescription.xml": MODEL_DESCRIPTION}
    assert summary.metadata == scan_log(damaged).metadata
    assert not needs_recovery(path)


def test_a_corrupt_chunk_is_left_out_and_the_rest_kept(log) -> None:
    path, written = log
    data = bytearray(path.read_bytes())
    layout = _chunk_layout(path)
    start, end, n_lost = layout[3]
    data[(start + end) // 2] ^= 0x5A
    path.write_bytes(bytes(data[: layout[-1][1]]))  # also cut: no summary
    report = recover_log(path)
    before = sum(n for _, _, n in layout[:3])
    expected = written[:before] + written[before + n_lost: sum(n for _, _, n in layout)]
    assert _as_pairs(read_log(path)) == expected
    assert report.notes and any(f"byte {start}" in n for n in report.notes)
    assert len(_indexed(path)) == len(expected)
