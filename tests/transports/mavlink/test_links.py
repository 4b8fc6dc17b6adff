"""MAVLink over TCP and over a serial line (two pseudo-terminals joined as a null modem), with
the real controller process on the other end, started by the testbench or by hand; and the
bad link input refused before anything starts."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import pytest

from hil.transports.mavlink.links import Address
from hil.transports.mavlink.links.stream import Framer
from hil.transports.mavlink.links.tcp import TcpClientLink
from tests.transports.mavlink.conftest import ROOT, Bench, controller
from tests.transports.mavlink.null_modem import NullModem


def _run(path, out) -> tuple[subprocess.CompletedProcess, dict]:
    done = subprocess.run([sys.executable, "-m", "testbench.cli", "run", str(path), "--out",
                           str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    result = out / "result.json"
    return done, json.loads(result.read_text()) if result.exists() else {}


def _scenario(scenario, address: str, clock: str = "lockstep", duration: float = 10.0,
              controller_link: str = "", period: float = 0.1):
    ctl = f'\nlink = "{controller_link}"' if controller_link else ""
    return scenario({'clock = "lockstep"': f'clock = "{clock}"',
                     "duration = 60.0": f"duration = {duration}",
                     "period = 0.1\n": f"period = {period}{ctl}\n",
                     'address = "udp:127.0.0.1:0"': f'address = "{address}"'})


def test_tcp_lockstep_with_the_controller_started_by_the_testbench(scenario, tmp_path):
    done, r = _run(_scenario(scenario, "tcp:127.0.0.1:0"), tmp_path / "run")
    assert done.returncode == 0 and r["verdict"] == "pass", (r.get("reasons"), done.stderr)
    assert r["commands"] == r["samples"] == 100
    assert r["transport"]["peers"]["controller"]["address"].startswith("tcp:127.0.0.1:")


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_serial_with_the_controller_started_by_the_testbench(scenario, tmp_path, clock):
    with NullModem() as nm:
        path = _scenario(scenario, f"serial:{nm.a}:921600", clock,
                         controller_link=f"serial:{nm.b}:921600")
        done, r = _run(path, tmp_path / "run")
    assert done.returncode == 0 and r["verdict"] == "pass", (r.get("reasons"), done.stdout)
    assert r["commands"] >= r["samples"] - 2 and r["samples"] == 100
    link = r["transport"]["link"]
    assert link["baud"] == 921600 and link["pseudo_terminal"]
    if clock == "lockstep":  # 245 bytes at 921600 baud: 2.66 ms, so the next 5 ms step
        assert r["metrics"]["timing"]["latency_ms"]["p50"] == pytest.approx(5.0)
    assert "Traceback" not in (tmp_path / "run" / "controller.log").read_text()


def test_serial_with_a_controller_started_by_hand(scenario, tmp_path):
    with NullModem() as nm:
        path = _scenario(scenario, f"serial:{nm.a}:921600", "realtime", duration=6.0)
        bench = Bench(str(path), "--out", str(tmp_path / "run"), "--external")
        bench.wait_for(f"waiting for an external controller at serial:{nm.a}:921600")
        ctrl = controller(f"serial:{nm.b}:921600")
        out = bench.finish()
        _, err = ctrl.communicate(timeout=60)
    assert ctrl.returncode == 0, err
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    assert r["verdict"] == "pass", (r["reasons"], out)
    assert r["controller"]["pid"] is None and r["commands"] >= r["samples"] - 2


def test_bad_link_input_is_refused_before_anything_starts(scenario, tmp_path):
    with NullModem() as nm:
        holder = subprocess.Popen(
            [sys.executable, "-c", "import serial, sys; p = serial.Serial(sys.argv[1], 9600, "
             "exclusive=True); print('held', flush=True); sys.stdin.read()", nm.b],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        cases = {
            "serial:/dev/nonexistent-tty:57600": "an existing serial device",
            f"serial:{nm.b}:57600": "busy",
            "udp:127.0.0.1": "expected 'udp:HOST:PORT'",
            f"serial:{nm.a}:9600": "a baud rate the messages fit",
        }
        for address, expected in cases.items():
            done, _ = _run(_scenario(scenario, address), tmp_path / "never")
            assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
            assert "link.address" in done.stderr and address in done.stderr, done.stderr
            assert expected in done.stderr, done.stderr
            assert not (tmp_path / "never").exists()
        holder.stdin.close()
        holder.wait(timeout=10)
    done, _ = _run(_scenario(scenario, f"serial:{tmp_path}:57600"), tmp_path / "never")
    assert done.returncode == 2 and "a serial device (a character device" in done.stderr


def test_the_framer_finds_frames_in_a_stream_and_recovers_from_damage():
    from hil.transports.mavlink import codec as mc

    codec = mc.MavlinkCodec(1, 1)
    frames = [codec.encode(mc.odometry(k * 0.1, {"x": k})).data for k in range(4)]
    damaged = bytearray(frames[1])
    damaged[1] = 17  # a wrong length: the CRC fails, the search goes on
    stream = b"\x00noise\xfd" + frames[0] + bytes(damaged) + frames[2] + frames[3]
    f = Framer()
    got = [x for i in range(0, len(stream), 7) for x in f.feed(stream[i:i + 7])]
    assert got == [frames[0], frames[2], frames[3]] and f.skipped > 0


def test_a_tcp_controller_that_finds_no_plant_says_so():
    with pytest.raises(Exception, match="cannot connect to TCP"):
        TcpClientLink(Address.parse("tcp:127.0.0.1:1"), timeout=0.3)


def test_a_serial_line_delays_each_frame_by_its_bytes_and_the_queue_before_it():
    """At 57600 baud a 245-byte ODOMETRY takes 245 x 10 / 57600 = 42.5 ms on the wire; a
    second one sent at the same time leaves when the first has, 85 ms after both."""
    from hil.impair import Impairment, ImpairmentSpec, link_rng
    from hil.impaired_link import ImpairedLink
    from hil.transports.mavlink import codec as mc
    from hil.transports.mavlink.links import connect, listen

    with NullModem() as nm:
        plant = listen(Address.parse(f"serial:{nm.a}:57600"))
        far = connect(Address.parse(f"serial:{nm.b}:57600"))
        seen: list = []
        link = ImpairedLink(plant, *(Impairment(ImpairmentSpec(), link_rng(0, "mav0", d))
                                     for d in ("to_controller", "to_plant")),
                            observer=lambda d, c: seen.append(c), clock=lambda: 0.0)
        try:
            codec = mc.MavlinkCodec(1, 1)
            for k in range(2):
                link.send(codec.encode(mc.odometry(k * 0.1, {"x": 1.0})), {}, 0.0)
            assert link.next_to_controller(0.042) is None
            first = link.next_to_controller(0.0426)
            assert first is not None and first.deliver_t == pytest.approx(245 * 10 / 57600)
            assert link.next_to_controller(0.08) is None
            second = link.next_to_controller(0.09)
            assert second is not None and second.deliver_t == pytest.approx(2 * 0.0425347, 1e-4)
        finally:
            link.close()
            far.close()


def test_a_ground_station_watches_over_tcp_beside_the_controller(scenario, tmp_path):
    from tests.transports.mavlink.conftest import actor, actor_result, free_port

    port = free_port(socket.SOCK_STREAM)
    path = _scenario(scenario, f"tcp:127.0.0.1:{port}", "realtime", duration=6.0)
    bench = Bench(str(path), "--out", str(tmp_path / "run"), "--external")
    bench.wait_for(f"waiting for an external controller at tcp:127.0.0.1:{port}")
    gcs = actor("gcs", "--target", f"tcp:127.0.0.1:{port}", "--seconds", "150")
    ctrl = controller(f"tcp:127.0.0.1:{port}")
    out = bench.finish()
    _, err = ctrl.communicate(timeout=60)
    seen = actor_result(gcs)
    assert ctrl.returncode == 0, err
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    assert r["verdict"] == "pass", (r["reasons"], out)
    assert seen["odometry"] >= 0.5 * r["samples"] and seen["poweroff"]
    (w,) = r["transport"]["peers"]["watchers"].values()
    assert w["type"] == 6 and w["frames_sent"] >= seen["odometry"]


def test_a_plant_on_every_interface_is_named_by_loopback_on_the_controller_side():
    """A plant listening on 0.0.0.0 hands the controller `udp:0.0.0.0:PORT`; its datagrams
    come from 127.0.0.1, so the controller's end must name the plant so (else its screen
    would refuse every sample as foreign)."""
    from hil.link import Frame
    from hil.transports.mavlink.links.udp import UdpLink

    plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plant.bind(("127.0.0.1", 0))  # where a 0.0.0.0 plant answers from
    plant.settimeout(10.0)
    port = plant.getsockname()[1]
    ctrl = UdpLink.connect(Address.parse(f"udp:0.0.0.0:{port}"))
    try:
        assert ctrl.peer_source == f"udp:127.0.0.1:{port}"
        ctrl.send(Frame(b"hello"))
        data, addr = plant.recvfrom(100)
        assert data == b"hello"
        plant.sendto(b"sample", addr)
        got = ctrl.recv(10.0)
        assert got is not None and got.data == b"sample"
        assert got.source == ctrl.peer_source
    finally:
        ctrl.close()
        plant.close()


def test_idle_tcp_connections_cannot_lock_the_controller_out(scenario, tmp_path):
    """Sixteen connections that never send a frame fill the plant's slots; the controller's
    connection makes room by closing the oldest idle one, and the run passes."""
    from hil.transports.mavlink.links.tcp import MAX_CONNECTIONS
    from tests.transports.mavlink.conftest import free_port

    port = free_port(socket.SOCK_STREAM)
    path = _scenario(scenario, f"tcp:127.0.0.1:{port}", duration=3.0)
    bench = Bench(str(path), "--out", str(tmp_path / "run"), "--external")
    bench.wait_for("waiting for an external controller")
    idle = [socket.create_connection(("127.0.0.1", port), timeout=10.0)
            for _ in range(MAX_CONNECTIONS)]
    try:
        ctrl = controller(f"tcp:127.0.0.1:{port}")
        out = bench.finish()
        _, err = ctrl.communicate(timeout=60)
    finally:
        for s in idle:
            s.close()
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    assert r["verdict"] == "pass", (r["reasons"], out, err)
    assert r["commands"] == r["samples"] == 30
