"""result.json's metrics come from the messages the run handed over as it wrote them
(testbench.results.handover), not from reading log.mcap back; they must be the log's."""

from __future__ import annotations

from pathlib import Path

from testbench.log.writer import RunLogWriter
from testbench.results.handover import MessageTap
from testbench.results.metrics import compute_metrics
from testbench.running.run import load_reference, run_scenario
from testbench.scenario.schema import load_scenario

IMPAIRED = """
[link.impair.to_plant]
loss = 0.2
duplicate = 0.1
[link.impair.to_controller]
loss = 0.1
"""


def _read_back(scenario, log: Path) -> dict:
    limits = {s.name: s.limits for s in scenario.binding.actuators.values()}
    return compute_metrics(log, load_reference(scenario), scenario.controller.period,
                           scenario.clock, limits, scenario.realtime_factor,
                           getattr(scenario, "tracking", None))


def test_handed_over_metrics_equal_the_logs(make_scenario, tmp_path):
    path = make_scenario(**{"duration = 60.0": "duration = 3.0",
                            "seed = 1": "seed = 7"})
    path.write_text(path.read_text() + IMPAIRED)
    scenario = load_scenario(path)
    r = run_scenario(scenario, tmp_path / "run", say=lambda *_: None).result
    frames = r["metrics"]["timing"]["frames"]
    assert frames["dropped"] > 0 and frames["to_plant"]["duplicated"] > 0  # fates exercised
    assert r["metrics"]["tracking"]["rmse_pos_m"] is not None
    assert r["metrics"] == _read_back(scenario, Path(r["log"]))


def test_a_tap_that_gives_up_reads_the_log_back(tmp_path):
    writer = RunLogWriter(tmp_path / "log.mcap", background_flush=False)
    tap = MessageTap(writer, max_messages=2)
    assert tap.active
    cid = writer.channel("/events", "e", {"type": "object"})
    other = writer.channel("/foxglove/pose", "p", {"type": "object"})  # not a metrics topic
    writer.write(cid, 0.0, {"kind": "a"})
    writer.write(other, 0.0, {"x": 1})
    writer.write(cid, 0.05, {"kind": "b"})
    assert [m.data["kind"] for m in tap.messages() or []] == ["a", "b"]
    writer.write(cid, 0.1, {"kind": "c"})  # past max_messages: kept no more
    writer.close()
    assert tap.messages() is None


def test_library_write_path_is_not_tapped(tmp_path):
    writer = RunLogWriter(tmp_path / "log.mcap", background_flush=False, fast=False)
    tap = MessageTap(writer)
    writer.close()
    assert not tap.active and tap.messages() is None


def test_a_message_orjson_refuses_is_decoded_as_the_reader_does(tmp_path):
    writer = RunLogWriter(tmp_path / "log.mcap", background_flush=False)
    tap = MessageTap(writer)
    cid = writer.channel("/events", "e", {"type": "object"})
    writer.write(cid, 0.0, {"kind": "a"})
    writer.write(cid, 0.1, {"kind": "big", "n": 1 << 70})  # orjson writes it; the stdlib reads it
    writer.close()
    kinds = [(m.data["kind"], m.data.get("n")) for m in tap.messages() or []]
    assert kinds == [("a", None), ("big", 1 << 70)]


def test_a_tap_past_its_byte_budget_reads_the_log_back(tmp_path):
    writer = RunLogWriter(tmp_path / "log.mcap", background_flush=False)
    tap = MessageTap(writer, max_bytes=200)
    cid = writer.channel("/events", "e", {"type": "object"})
    writer.write(cid, 0.0, {"kind": "a"})
    assert tap.messages() is not None
    writer.write(cid, 0.1, {"kind": "b", "text": "x" * 300})  # over 200 bytes kept
    writer.close()
    assert tap.messages() is None


def test_messages_across_decode_slices_keep_their_order(tmp_path, monkeypatch):
    import testbench.results.handover as handover

    monkeypatch.setattr(handover, "SLICE", 3)
    writer = RunLogWriter(tmp_path / "log.mcap", background_flush=False)
    tap = MessageTap(writer)
    cid = writer.channel("/events", "e", {"type": "object"})
    for i in range(8):
        writer.write(cid, 0.01 * i, {"kind": "k", "i": i, "n": (1 << 70) if i == 4 else 0})
    writer.close()
    got = [(m.data["i"], m.data["n"]) for m in tap.messages() or []]
    assert got == [(i, (1 << 70) if i == 4 else 0) for i in range(8)]  # slice 2 one by one


def test_the_writers_record_hook_sees_the_bytes_the_log_holds(tmp_path):
    import json

    from testbench.log.reader import read_log

    seen: list[tuple[int, int, int, bytes]] = []

    def wrap(add):
        def hooked(cid, seq, log_ns, pub_ns, data):
            seen.append((cid, seq, log_ns, data))
            add(cid, seq, log_ns, pub_ns, data)
        return hooked

    writer = RunLogWriter(tmp_path / "log.mcap", background_flush=False)
    assert writer.hook_records(wrap)
    cid = writer.channel("/events", "e", {"type": "object"})
    for k in range(3):
        writer.write(cid, 0.1 * k, {"kind": f"k{k}", "n": k})
    writer.close()
    back = list(read_log(tmp_path / "log.mcap"))
    assert [s[1] for s in seen] == [0, 1, 2]
    assert [json.loads(s[3]) for s in seen] == [m.data for m in back]
    assert [s[2] for s in seen] == [m.log_time_ns for m in back]
    library = RunLogWriter(tmp_path / "lib.mcap", background_flush=False, fast=False)
    assert not library.hook_records(wrap)
    library.close()


class _Seen:
    """A collector that notes what it is given, in order."""

    def __init__(self, fail_at: int = -1) -> None:
        self.got: list[tuple[str, object]] = []
        self.fail_at = fail_at

    def add(self, m) -> None:
        if len(self.got) == self.fail_at:
            raise KeyboardInterrupt  # a stop signal raised inside the collection
        self.got.append((m.topic, m.data))


def _write_some(writer, cid, first: int, n: int) -> None:
    for i in range(first, first + n):
        writer.write(cid, 0.01 * i, {"kind": "k", "i": i, "n": (1 << 70) if i == 5 else 0})


def test_collected_a_few_at_a_time_gives_every_message_once_in_order(tmp_path):
    writer = RunLogWriter(tmp_path / "log.mcap", background_flush=False)
    tap = MessageTap(writer)
    cid = writer.channel("/events", "e", {"type": "object"})
    seen = _Seen()
    tap.collect(seen)
    assert not tap.advance(4)  # nothing kept yet
    _write_some(writer, cid, 0, 7)
    assert tap.advance(4)  # 4 of 7: more to come
    _write_some(writer, cid, 7, 3)
    assert tap.advance(4)  # 8 of 10; the batch holding the one orjson refuses: one by one
    writer.close()
    rest = tap.rest()
    assert rest is not None and rest[0] is seen
    rest_items = [(m.topic, m.data) for m in rest[1]]
    everything = [(m.topic, m.data) for m in tap.messages() or []]
    assert seen.got + rest_items == everything
    assert [d["i"] for _, d in everything] == list(range(10))
    assert everything[5][1]["n"] == 1 << 70


def test_a_collection_cut_short_starts_again_from_the_first_message(tmp_path):
    writer = RunLogWriter(tmp_path / "log.mcap", background_flush=False)
    tap = MessageTap(writer)
    cid = writer.channel("/events", "e", {"type": "object"})
    seen = _Seen(fail_at=3)
    tap.collect(seen)
    _write_some(writer, cid, 0, 6)
    try:
        tap.advance(6)
    except KeyboardInterrupt:
        pass
    assert not tap.advance(6)  # not resumed on a half-fed collector
    writer.close()
    rest = tap.rest()
    assert rest is not None and rest[0] is None
    assert [m.data["i"] for m in rest[1]] == list(range(6))


def test_a_run_collects_its_metrics_while_it_waits_for_its_controller(make_scenario, tmp_path,
                                                                      monkeypatch):
    """Lockstep: the answer waits feed the metrics (Recorder.idle), and result.json's metrics
    are still the log's own."""
    fed: list[int] = []
    rest = MessageTap.rest

    def noted(self):
        fed.append(self._fed)
        return rest(self)

    monkeypatch.setattr(MessageTap, "rest", noted)
    path = make_scenario(**{"duration = 60.0": "duration = 3.0"})
    scenario = load_scenario(path)
    r = run_scenario(scenario, tmp_path / "run", say=lambda *_: None).result
    assert fed and fed[0] > 0
    assert r["metrics"] == _read_back(scenario, Path(r["log"]))
