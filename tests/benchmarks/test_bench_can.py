"""The CAN round-trip benchmark at a tiny size: JSON shape and sane numbers, no timing limits
(the machine is shared, so a threshold would only test the load)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from benchmarks import __main__ as bm
from benchmarks import bench_can


def positive(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) and x > 0


def test_can_round_trip_shape_and_sanity():
    res = bench_can.run(n_round_trips=50, n_codec=200)
    json.dumps(res, allow_nan=False)  # strict JSON as the runner writes it
    assert set(res) == {"rtt", "codec"}
    rtt = res["rtt"]
    assert rtt["n"] == 50 and rtt["warmup"] > 0
    for key in ("p50_ms", "p99_ms", "max_ms", "mean_ms", "wire_time_ms"):
        assert positive(rtt[key]), key
    assert rtt["p50_ms"] <= rtt["p99_ms"] <= rtt["max_ms"]
    assert rtt["thrust_mismatch"] == 0  # the node reported the set-point it was given
    assert rtt["child_exit"] == 0

    load = rtt["bus_load"]
    n_all = rtt["n"] + rtt["warmup"]
    assert load["sent"] == n_all + 1  # the commands and the STOPPING heartbeat
    assert load["received"] >= n_all  # every status (and the node's hello heartbeats)
    assert load["timed_frames"] == 2 * rtt["n"] and load["rejected"] == {}
    assert load["bits_per_round_trip"] == pytest.approx(load["timed_bits"] / rtt["n"])
    for key in ("bits", "mean_load", "peak_load", "timed_s", "timed_mean_load"):
        assert positive(load[key]), key

    child = rtt["child"]
    assert child is not None and child["answered"] == n_all
    assert child["stopped_by"] == "stopping" and child["received"] == n_all + 1

    codec = res["codec"]
    assert codec["n"] == 200
    for msg in ("THR1_CMD", "THR1_STATUS"):
        c = codec[msg]
        assert c["bytes"] == 8
        assert positive(c["encode_us"]) and positive(c["decode_us"])
        assert c["encode_decode_us"] == pytest.approx(c["encode_us"] + c["decode_us"])


def test_can_rtt_is_a_section():
    assert bm.SECTIONS["can_rtt"] is bench_can.run
    assert bm.SIZES["can_rtt"] == ({"n_round_trips": 2000}, {"n_round_trips": 200})


def test_node_stops_at_end_of_stdin():
    """Closing the child's stdin ends it, even with no controller on the bus."""
    address = bench_can.CanAddress.fresh()
    child = subprocess.Popen(
        [sys.executable, "-m", "benchmarks.bench_can", "--node", "--link", str(address),
         "--binding", str(bench_can.BINDING)],
        cwd=bench_can.REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        out, _ = child.communicate(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == 0
    stats = json.loads(out.strip().splitlines()[-1])
    assert stats["stopped_by"] == "stdin" and stats["answered"] == 0
    assert stats["sent"] >= 1  # its hello heartbeat(s)


def test_rejects_no_round_trips():
    with pytest.raises(ValueError):
        bench_can.round_trips(n=0)
    with pytest.raises(ValueError):
        bench_can.codec_cost(n=0)


def test_silent_node_is_an_error_and_is_killed(monkeypatch):
    """A child that never announces itself: RuntimeError, and no process is left behind."""
    started: list[subprocess.Popen] = []

    def silent(address, binding):
        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        started.append(child)
        return child

    monkeypatch.setattr(bench_can, "_start_node", silent)
    with pytest.raises(RuntimeError, match="PLANT_HEARTBEAT"):
        bench_can.round_trips(n=5, startup_timeout=0.5)
    assert len(started) == 1 and started[0].poll() is not None
