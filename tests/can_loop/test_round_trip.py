"""CanPlantPort <-> CanControllerEndpoint between two OS processes over udp_multicast, driven
by the real lockstep PlantLoop: handshake, SYNC -> answer with counters, telemetry and the
reference, thruster status, partial commands, POWEROFF."""

from __future__ import annotations

import pytest

from tests.can_loop.conftest import BINDING, DropWhen, finish

NODE = ["-m", "tests.can_loop.endpoint_node"]


def _x(t: float) -> float:
    return round(-8.0 + 10.0 * t, 9)


def test_sample_answer_round_trip_with_counters(make_bench) -> None:
    bench = make_bench()
    proc = bench.start([*NODE, str(bench.address), str(BINDING)])
    bench.handshake(proc)
    assert bench.port.controller_state == 0  # BOOT until the first SYNC
    loop = bench.run(duration=0.05)  # 5 samples at 10 ms, plant step 5 ms
    code, seen, err = finish(proc)
    assert code == 0, err
    assert seen["poweroff"] and seen["answered"] == 5 and seen["duplicates"] == 0
    assert loop.stats.samples == 5 and loop.stats.commands == 5 and not loop.stats.aborted
    # every sample's command: thrust_i = 10 i + x(sample), applied at the sample's own step
    assert [s for _, s, _ in bench.rec.inputs_log] == pytest.approx([0.0, 0.01, 0.02, 0.03,
                                                                     0.04])
    for t, sample_t, values in bench.rec.inputs_log:
        assert t == pytest.approx(sample_t)
        assert values == pytest.approx({f"thrust_{i}": 10 * i + _x(sample_t)
                                        for i in range(1, 7)}, abs=0.011)  # 0.02 N raw step
    # counters: SYNC k, and each command echoes it (seq = counter in the frame log)
    sent = [c.meta for d, c in bench.rec.copies if d == "to_controller"]
    syncs = [m for m in sent if m["msg_type"] == "SYNC"]
    assert [m["seq"] for m in syncs] == [0, 1, 2, 3, 4]
    assert all(m["is_sample"] for m in syncs)
    cmds = [c.meta for d, c in bench.rec.copies if d == "to_plant"
            and c.meta["msg_type"] == "THR4_CMD"]
    assert [m["seq"] for m in cmds] == [0, 1, 2, 3, 4]
    assert [m["answers"] for m in cmds] == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04])
    # telemetry and the reference point, per sample
    tel = {(round(s, 3), n): v for _, s, n, v in bench.rec.telemetry_log}
    assert tel[(0.02, "solve_ms")] == pytest.approx(1.5) and tel[(0.02, "iters")] == 3
    assert tel[(0.02, "ref_x")] == pytest.approx(_x(0.02) + 1.0, abs=1e-5)
    assert tel[(0.02, "ref_psi")] == pytest.approx(1.5, abs=1e-6)
    # the nodes answered every command: 6 status frames per sample reached the controller
    assert bench.port.status_sent >= 30
    assert seen["statuses"] == [f"thrust_{i}" for i in range(1, 7)]
    assert bench.port.stats()["rejected"] == {} and seen["rejected"] == {}


def test_lost_thruster_frame_leaves_its_previous_set_point(make_bench) -> None:
    drop = DropWhen(lambda m: m.get("msg_type") == "THR3_CMD" and m.get("seq") == 2)
    bench = make_bench(to_plant=drop)
    proc = bench.start([*NODE, str(bench.address), str(BINDING)])
    bench.handshake(proc)
    loop = bench.run(duration=0.04)
    assert finish(proc)[0] == 0
    assert loop.stats.commands == 4
    partial = {round(s, 3): v for _, s, v in bench.rec.inputs_log}
    assert set(partial[0.02]) == {"thrust_1", "thrust_2", "thrust_4", "thrust_5", "thrust_6"}
    assert set(partial[0.03]) == {f"thrust_{i}" for i in range(1, 7)}
    # during 0.02 .. 0.03 the plant's thrust_3 still has sample 0.01's value
    at = {round(t, 3): inputs for t, inputs in bench.plant.history}
    assert at[0.025]["thrust_3"] == pytest.approx(30 + _x(0.01), abs=0.011)
    assert at[0.025]["thrust_1"] == pytest.approx(10 + _x(0.02), abs=0.011)
    assert at[0.035]["thrust_3"] == pytest.approx(30 + _x(0.03), abs=0.011)


def test_dropped_sync_is_not_waited_for_and_dropped_nav_holds(make_bench) -> None:
    drop = DropWhen(lambda m: (m.get("msg_type") == "SYNC" and m.get("seq") == 1)
                    or (m.get("msg_type") == "NAV_POS_XY" and m.get("fields", {}).get("X")
                        == pytest.approx(_x(0.03))))
    bench = make_bench(to_controller=drop)
    proc = bench.start([*NODE, str(bench.address), str(BINDING)])
    bench.handshake(proc)
    loop = bench.run(duration=0.05)
    code, seen, _ = finish(proc)
    assert code == 0 and seen["answered"] == 4 and loop.stats.commands == 4
    applied = {round(s, 3): v for _, s, v in bench.rec.inputs_log}
    assert 0.01 not in applied
    # sample 0.03 lost its NAV_POS_XY: the controller used the x of 0.02
    assert applied[0.03]["thrust_1"] == pytest.approx(10 + _x(0.02), abs=0.011)
