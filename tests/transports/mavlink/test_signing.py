"""MAVLink 2 signing on a real run: the signed loop passes, unsigned and wrongly signed
commands from another process never reach the actuators and are counted; a key file of the
wrong length is refused before anything starts."""

from __future__ import annotations

import base64
import json
import subprocess
import sys

from pymavlink.dialects.v20 import common as mav

from hil.transports.mavlink.signing import Verifier, now_stamp
from testbench.log.reader import read_log
from tests.transports.mavlink.conftest import (
    ROOT,
    Bench,
    actor,
    actor_result,
    controller,
    free_port,
)
from tests.transports.mavlink.test_peers import _spoofed_values

KEY = bytes(range(32))


def _signed(scenario, tmp_path, address: str = "udp:127.0.0.1:0", clock: str = "lockstep",
            duration: float = 20.0):
    key = tmp_path / "mavlink.key"
    key.write_bytes(KEY)
    return scenario({'clock = "lockstep"': f'clock = "{clock}"',
                     "duration = 60.0": f"duration = {duration}",
                     'address = "udp:127.0.0.1:0"': f'address = "{address}"\n'
                                                    'signing_key = "mavlink.key"'})


def test_the_signed_loop_passes_and_every_frame_is_signed(scenario, tmp_path):
    path = _signed(scenario, tmp_path)
    out = subprocess.run([sys.executable, "-m", "testbench.cli", "run", str(path), "--out",
                          str(tmp_path / "run")], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    assert out.returncode == 0 and r["verdict"] == "pass", (r["reasons"], out.stdout)
    sig = r["transport"]["peers"]["signing"]
    assert sig["unsigned"] == sig["bad_signature"] == sig["replayed"] == 0
    assert sig["signed_ok"] > r["commands"]
    frames = [m.data for m in read_log(tmp_path / "run" / "log.mcap",
                                       ["/link/mav0/to_controller", "/link/mav0/to_plant"])]
    raws = [base64.b64decode(d["raw"]) for d in frames]
    assert raws and all(raw[0] == 0xFD and raw[2] & 0x01 for raw in raws)
    for f in (tmp_path / "run").iterdir():  # the secret is in no file of the run
        assert KEY not in f.read_bytes() and KEY.hex() not in f.read_text(errors="replace"), f


def test_unsigned_and_wrongly_signed_commands_never_reach_the_actuators(scenario, tmp_path):
    port = free_port()
    path = _signed(scenario, tmp_path, f"udp:127.0.0.1:{port}", clock="realtime",
                   duration=8.0)
    bench = Bench(str(path), "--out", str(tmp_path / "run"), "--external")
    line = bench.wait_for("waiting for an external controller")
    link = line.split(" at ", 1)[1].split(" (binding")[0]
    assert "signing_key=" in link  # the controller is told where the key is
    ctrl = controller(link)
    wrong = tmp_path / "wrong.key"
    wrong.write_bytes(bytes(32))
    target = f"udp:127.0.0.1:{port}"
    unsigned = actor("spoof-plant", "--blind", "--target", target, "--count", "100")
    badsig = actor("spoof-plant", "--blind", "--target", target, "--count", "50",
                   "--key", str(wrong))
    a, b = actor_result(unsigned), actor_result(badsig)
    out = bench.finish()
    _, err = ctrl.communicate(timeout=60)
    assert ctrl.returncode == 0, err
    r = json.loads((tmp_path / "run" / "result.json").read_text())
    assert r["verdict"] == "pass", (r["reasons"], out)
    sig = r["transport"]["peers"]["signing"]
    assert sig["unsigned"] == a["commands"] + a["takeover_heartbeats"]
    assert sig["bad_signature"] == b["commands"] + b["takeover_heartbeats"]
    log = tmp_path / "run" / "log.mcap"
    applied = {round(v, 9) for m in read_log(log, ["/plant/inputs"])
               for v in m.data["signals"].values()}
    assert not applied & _spoofed_values()
    audit = tmp_path / "audit.json"
    subprocess.run([sys.executable, "-m", "testbench.cli", "audit", str(log), "--json",
                    str(audit)], cwd=ROOT, check=True, capture_output=True, timeout=120)
    refused = json.loads(audit.read_text())["link"]["/link/mav0/to_plant"]["refused"]
    assert refused == {"bad_signature": sig["bad_signature"], "unsigned": sig["unsigned"]}


def test_a_key_of_the_wrong_length_is_refused_before_anything_starts(scenario, tmp_path):
    path = _signed(scenario, tmp_path)
    (tmp_path / "mavlink.key").write_bytes(b"short secret\n")
    out = subprocess.run([sys.executable, "-m", "testbench.cli", "run", str(path), "--out",
                          str(tmp_path / "run")], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "link.signing_key" in out.stderr and "mavlink.key" in out.stderr
    assert "13 bytes" in out.stderr and "exactly 32 bytes" in out.stderr
    assert "short secret" not in out.stderr
    assert not (tmp_path / "run").exists()


def test_the_verifier_follows_the_spec_rules():
    signer = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key, signer.signing.sign_outgoing = KEY, True
    signer.signing.timestamp = now_stamp()
    v = Verifier(KEY)
    beat = mav.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3)
    first, second = beat.pack(signer), beat.pack(signer)
    assert v.check(first) is None and v.check(second) is None
    assert v.check(first) == "replayed"  # a timestamp not newer than the stream's last
    forged = bytearray(beat.pack(signer))
    forged[-12:-6] = (now_stamp() + 10**9).to_bytes(6, "little")  # far future, bad signature
    assert v.check(bytes(forged)) == "bad_signature"
    assert v.check(beat.pack(signer)) is None  # a forged frame moved no stream on
    old = mav.MAVLink(None, srcSystem=2, srcComponent=1)
    old.signing.secret_key, old.signing.sign_outgoing = KEY, True
    old.signing.timestamp = now_stamp() - 2 * 6_000_000  # a new stream two minutes behind
    assert v.check(beat.pack(old)) == "replayed"
    assert v.check(mav.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 3).pack(
        mav.MAVLink(None))) == "unsigned"
