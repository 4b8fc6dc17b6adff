"""The shipped DBC and the codec: frames fit, the paper's values round-trip, bad input is
reported precisely or counted, never a crash."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

from hil.errors import ConfigError
from hil.link import Frame
from hil.transports.can.binding import load_can_binding
from hil.transports.can.codec import CanCodec, CanProtocol, CanRangeError, SyncCounter
from tests.can.conftest import BINDING, DBC

# The paper's values (Sec. 5): starts [-10, 4, 2, pi/3] and [-8, 1, 2, pi/3], |v| <= 0.5 m/s,
# thrust |u_i| <= 500 N; plus a wound-up heading and the 40 % error case's larger rates.
PAPER_STATE = dict(x=-10.0, y=4.0, z=2.0, psi=math.pi / 3, u=-0.5, v=0.5, w=-0.3, r=0.2)


def test_every_frame_is_classic_8_bytes_with_documented_signals() -> None:
    codec = CanCodec(DBC)
    ids = [m.frame_id for m in codec.db.messages]
    # 18 of the period (SYNC, 4 NAV, telemetry, 6 CMD, 6 STATUS) + 2 CTRL_REF + 2 heartbeats
    assert len(ids) == 22 and 0x080 in ids and all(i <= 0x7FF for i in ids)
    for msg in codec.db.messages:
        assert msg.length == 8 and not msg.is_extended_frame and msg.comment
        assert sum(s.length for s in msg.signals) <= 64
        for sig in msg.signals:
            assert sig.comment, f"{msg.name}.{sig.name} is undocumented"
            assert sig.minimum is not None and sig.maximum is not None


def test_paper_values_round_trip_without_clipping(protocol: CanProtocol) -> None:
    for state in (PAPER_STATE, dict(PAPER_STATE, x=-8.0, y=1.0, psi=-7.5)):
        frames = protocol.state_frames(state)
        out = {}
        for f in frames:
            out |= protocol.state_values(protocol.decode(f))
        for name, value in state.items():
            assert out[name] == pytest.approx(value, abs=1e-5 if name in "xyz" else 1e-6)
    for value in (500.0, -500.0, 123.45, 0.02):
        cmd = protocol.decode(protocol.command_frames(7, {"thrust_3": value})[0])
        name, got, echo = protocol.command_value(cmd)
        assert (name, echo) == ("thrust_3", 7)
        assert got == pytest.approx(value, abs=0.01 + 1e-9)  # half an LSB
    sync = protocol.decode(protocol.sync_frame(255, 59.99))
    assert sync.signals["Counter"] == 255 and sync.signals["SimTime"] == pytest.approx(59.99)
    tel = protocol.decode(protocol.telemetry_frame(3, {"solve_ms": 12.345, "status": 1}))
    assert tel.signals["SolveTime"] == pytest.approx(12.345) and tel.signals["Status"] == 1
    assert not protocol.codec.clipped and protocol.codec.rejections.total == 0


def test_status_frame_ranges(protocol: CanProtocol) -> None:
    values = dict(Thrust=-500.0, Rpm=3500, Current=150.5, Temperature=-40, FaultSaturated=1,
                  Counter=42)
    dec = protocol.decode(protocol.codec.encode("THR5_STATUS", values))
    for k, v in values.items():
        assert dec.signals[k] == pytest.approx(v, abs=0.01)


def test_out_of_range_is_clipped_and_counted_or_an_error() -> None:
    codec = CanCodec(DBC)
    frame = codec.encode("THR1_CMD", {"Setpoint": 2000.0, "Counter": 1})
    assert codec.decode(frame).signals["Setpoint"] == 650.0
    assert codec.clipped["THR1_CMD.Setpoint"] == 1
    strict = CanCodec(DBC, out_of_range="error")
    with pytest.raises(CanRangeError, match=r"THR1_CMD\.Setpoint = 2000.0 .*\[-650, 650\]"):
        strict.encode("THR1_CMD", {"Setpoint": 2000.0})


def test_bad_frames_are_counted_rejections() -> None:
    codec = CanCodec(DBC)
    assert codec.decode(Frame(bytes(8), 0x555)) is None
    assert codec.decode(Frame(bytes(4), 0x080)) is None
    # raw int16 -32768 * 0.02 = -655.36 N, outside the DBC range [-650, 650]
    assert codec.decode(Frame(b"\x00\x80" + bytes(6), 0x201)) is None
    assert dict(codec.rejections.counts) == {"unknown_id": 1, "wrong_length": 1,
                                             "out_of_range": 1}


def test_sync_counter_wraps_and_ages() -> None:
    sync = SyncCounter(254)
    assert [sync.next() for _ in range(4)] == [254, 255, 0, 1]
    assert SyncCounter.age(255, 1) == 2 and SyncCounter.age(1, 1) == 0


def _broken_dbc(tmp_path: Path, drop: str) -> Path:
    text = DBC.read_text()
    out = tmp_path / "broken.dbc"
    lines = [ln for ln in text.splitlines() if drop not in ln]
    out.write_text("\n".join(lines) + "\n")
    return out


def test_dbc_lacking_a_message_or_signal_names_both(tmp_path: Path) -> None:
    dbc = _broken_dbc(tmp_path, "SG_ Psi ")  # NAV_POS_Z_PSI without its Psi signal
    dbc_text = dbc.read_text().replace("BO_ 518 THR6_CMD", "BO_ 518 THR6_COMMAND")
    dbc.write_text(dbc_text)
    binding = tmp_path / "binding.toml"
    binding.write_text(BINDING.read_text().replace('dbc = "rov.dbc"', f'dbc = "{dbc}"'))
    with pytest.raises(ConfigError) as info:
        CanProtocol(load_can_binding(binding))
    text = str(info.value)
    assert "signals.state.psi.signal = 'Psi'" in text and "NAV_POS_Z_PSI" in text
    assert "signals.actuators.thrust_6.message = 'THR6_CMD'" in text and str(dbc) in text
    assert str(binding) in text


def test_bad_binding_and_bad_dbc_file(tmp_path: Path) -> None:
    binding = tmp_path / "b.toml"
    binding.write_text('transport = "can"\n[can]\ndbc = "missing.dbc"\n'
                       '[signals.state]\nx = { var = "x" }\n')
    with pytest.raises(ConfigError) as info:
        load_can_binding(binding)
    text = str(info.value)
    assert "can.dbc = 'missing.dbc'" in text and "can.sync" in text
    assert "signals.state.x.message" in text and "signals.state.x.signal" in text
    garbage = tmp_path / "garbage.dbc"
    garbage.write_text("BO_ this is not a dbc\n")
    with pytest.raises(ConfigError, match="garbage.dbc"):
        CanCodec(garbage)


def test_dbc_ships_beside_the_binding(tmp_path: Path) -> None:
    copy = tmp_path / "rov"
    shutil.copytree(BINDING.parent, copy, ignore=shutil.ignore_patterns("*.c"))
    assert load_can_binding(copy / "binding.toml").dbc == (copy / "rov.dbc").resolve()
