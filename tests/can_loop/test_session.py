"""Handshake and POWEROFF, bad frames on both sides (counted, never a crash), a DBC that lacks
a session frame, and the ROV controller entry points in the loop."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from hil.errors import ConfigError
from hil.link import Frame
from hil.transports.can.plant_port import REJECTED
from hil.transports.can.session import SessionProtocol, load_session_binding
from tests.can_loop.conftest import BINDING, ROOT, finish

NODE = ["-m", "tests.can_loop.endpoint_node"]
UNKNOWN = Frame(bytes(8), 0x123)
SHORT = Frame(bytes(4), 513)  # THR1_CMD with 4 bytes
OUT_OF_RANGE = Frame(b"\xff\x7f" + bytes(6), 513)  # Setpoint raw 32767 = 655.34 N > 650


def test_heartbeat_handshake_and_poweroff(make_bench) -> None:
    bench = make_bench()
    assert not bench.port.controller_seen
    proc = bench.start([*NODE, str(bench.address), str(BINDING)])
    bench.handshake(proc)
    assert bench.port.controller_seen and bench.port.controller_state == 0  # BOOT
    t0 = time.monotonic()
    bench.port.send_poweroff(0.0)
    code, seen, err = finish(proc)
    assert code == 0, err
    assert seen["poweroff"] and seen["answered"] == 0 and time.monotonic() - t0 < 5.0
    (_, copy), = [(d, c) for d, c in bench.rec.copies if c.meta["msg_type"] ==
                  "PLANT_HEARTBEAT"]
    assert copy.meta["fields"]["State"] == 2 and copy.reason == "control"


def test_plant_rejects_bad_frames_with_a_reason(make_bench) -> None:
    bench = make_bench()
    port = bench.port
    metas = port.accept([(f, time.monotonic()) for f in (UNKNOWN, SHORT, OUT_OF_RANGE)], 0.0)
    assert [m["msg_type"] for m in metas] == [REJECTED] * 3
    assert [m["reason"] for m in metas] == ["unknown_id", "wrong_length", "out_of_range"]
    assert metas[0]["msg_id"] == 0x123
    assert port.rejections.counts == {"unknown_id": 1, "wrong_length": 1, "out_of_range": 1}
    items: list = []
    assert port.deliver(0.0, items.append) == 3  # delivered, logged, rejected, no crash
    assert items == [] and port.receive_errors == 3
    assert [c.meta["rx_ok"] for d, c in bench.rec.copies if d == "to_plant"] == [False] * 3
    # a command echoing a counter no SYNC had answers nothing
    stray = port.proto.command_frames(77, {"thrust_1": 1.0})[0]
    (meta,) = port.accept([(stray, time.monotonic())], 0.0)
    assert "answers" not in meta and "77" in meta["reason"]
    port.deliver(0.0, items.append)
    assert items == [] and port.setpoints["unmatched"] == 1 and not port.unmatched


def test_endpoint_counts_bad_frames_and_keeps_answering(make_bench) -> None:
    bench = make_bench()
    proc = bench.start([*NODE, str(bench.address), str(BINDING)])
    bench.handshake(proc)
    nav = bench.port.proto.codec.frame_id("NAV_VEL_UV")
    for frame in (UNKNOWN, Frame(bytes(3), nav), Frame(b"\xff\xff\xff\x7f" + bytes(4), nav)):
        bench.link.inner.send(frame)  # U raw 2^31 - 1 = 2147 m/s > 50
    loop = bench.run(duration=0.03)
    code, seen, err = finish(proc)
    assert code == 0, err
    assert seen["answered"] == 3 and loop.stats.commands == 3
    assert seen["rejected"] == {"unknown_id": 1, "wrong_length": 1, "out_of_range": 1}


def test_dbc_without_a_session_frame_names_it(tmp_path: Path) -> None:
    dbc = tmp_path / "rov.dbc"
    dbc.write_text((ROOT / "fmus/rov/rov.dbc").read_text()
                   .replace("BO_ 1793 CTRL_HEARTBEAT", "BO_ 1793 CTRL_HB"))
    binding = tmp_path / "binding.toml"
    binding.write_text(BINDING.read_text())
    with pytest.raises(ConfigError) as err:
        SessionProtocol(load_session_binding(binding))
    text = str(err.value)
    assert "can.heartbeat.controller" in text and "CTRL_HEARTBEAT" in text and str(dbc) in text


@pytest.mark.parametrize("controller", ["nmpc", "bsc"])
def test_controller_entry_points_answer_and_exit_on_poweroff(make_bench,
                                                            controller: str) -> None:
    bench = make_bench()
    proc = bench.start(["-m", "controllers.rov_docking", "--controller", controller,
                        "--link", str(bench.address), "--binding", str(BINDING),
                        "--period", "0.01", "--scenario", "docking"])
    bench.handshake(proc)
    loop = bench.run(duration=0.05, timeout=20.0)
    code, _, err = finish(proc)
    assert code == 0, err
    assert loop.stats.commands == 5 and not loop.stats.aborted
    for _, _, values in bench.rec.inputs_log:
        assert len(values) == 6 and all(math.isfinite(v) and abs(v) <= 650 for v in
                                        values.values())
    tel = {(round(s, 3), n): v for _, s, n, v in bench.rec.telemetry_log}
    assert tel[(0.0, "status")] == 0 and tel[(0.0, "solve_ms")] >= 0
    # the trajectory starts at the measured pose [-8, 1, 2, 1.0]
    assert tel[(0.0, "ref_x")] == pytest.approx(-8.0, abs=1e-4)
    assert tel[(0.0, "ref_z")] == pytest.approx(2.0, abs=1e-4)
    assert tel[(0.0, "ref_psi")] == pytest.approx(1.0, abs=1e-5)
    assert bench.port.controller_state == 1  # ACTIVE after the first SYNC


def test_a_set_point_counts_only_for_the_current_sync(make_bench) -> None:
    """Applied only if it echoes the newest SYNC sent; else stale (an older recent SYNC),
    out_of_order (a newer one's set-point came first) or unmatched (no recent SYNC had the
    counter: never sent, or ahead of the newest, which mod 256 looks the same as >= 128
    periods late). Each is logged with the node's verdict and counted; none is applied."""
    bench = make_bench()
    port = bench.port
    items: list = []
    state = bench.plant.read_state()

    def offer(counter: int, value: float = 100.0) -> list[str | None]:
        frames = port.proto.command_frames(counter, {f"thrust_{i}": value for i in range(1, 7)})
        port.accept([(f, time.monotonic()) for f in frames], 0.0)
        before = len(bench.rec.copies)
        port.deliver(0.0, items.append)
        return [c.meta.get("ignored") for _, c in bench.rec.copies[before:]]

    for k in range(3):
        port.send_sample(0.01 * k, state)  # SYNC counters 0, 1, 2: the current one is 2
    assert offer(2) == [None] * 6 and [c.sample_t for c in items] == [0.02]
    assert offer(1) == ["out_of_order"] * 6  # the set-points for 2 came first
    port.send_sample(0.03, state)
    assert offer(2) == ["stale"] * 6  # late, but nothing newer came before it
    assert offer(9) == ["unmatched"] * 6  # no SYNC had counter 9 yet
    for k in range(4, 300):
        port.send_sample(0.01 * k, state)  # the newest has counter 299 % 256 = 43
    assert offer(44) == ["unmatched"] * 6  # ahead of the newest (or 255 periods late)
    assert offer((43 - 127) % 256) == ["stale"] * 6
    assert offer((43 - 128) % 256) == ["unmatched"] * 6
    assert offer(43) == [None] * 6
    assert [round(c.sample_t, 3) for c in items] == [0.02, 2.99]  # nothing else applied
    assert port.stats()["setpoints"] == {"current": 12, "stale": 12, "out_of_order": 6,
                                         "unmatched": 18}
    assert not port.unmatched
