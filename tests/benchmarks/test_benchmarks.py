"""Each benchmark at tiny sizes: the JSON has its shape and sane numbers (no timing limits:
the machine is shared, so a threshold here would only test the load)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from benchmarks import __main__ as bm
from benchmarks import bench_fmu, bench_loop, bench_mavlink
from testbench.scenario.schema import load_scenario


def positive(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x) and x > 0


def ordered(p: dict, suffix: str = "") -> bool:
    """p50 <= p99 <= max, all finite and non-negative."""
    vals = [p[f"p50{suffix}"], p[f"p99{suffix}"], p[f"max{suffix}"]]
    return all(math.isfinite(v) and v >= 0 for v in vals) and vals[0] <= vals[1] <= vals[2]


def check_targets(targets: dict) -> None:
    assert targets
    for t in targets.values():
        assert set(t) >= {"value", "target", "met"}
        assert isinstance(t["met"], bool)
        assert math.isfinite(t["value"]) and math.isfinite(t["target"])


def test_fmu_step_both_versions():
    res = bench_fmu.run(n_steps=300)
    assert set(res) == {"fmi2", "fmi3", "targets"}
    check_targets(res["targets"])
    for v in ("fmi2", "fmi3"):
        assert 0 < res["targets"][f"{v}_ratio_hil_over_bare_p50"]["limit"]
    for v, r in ((k, res[k]) for k in ("fmi2", "fmi3")):
        assert r["fmi_version"] == int(v[-1]) and r["n_steps"] == 300
        for side in ("hil", "bare_fmpy", "c_calls"):
            s = r[side]
            assert positive(s["p50_us"]) and positive(s["mean_us"])
            assert ordered(s, "_us")
        assert positive(r["ratio_hil_over_bare_p50"]) and positive(r["ratio_hil_over_bare_mean"])
        assert r["same_final_state"] is True  # same FMU, same inputs: the same trajectory


def test_fmu_step_rejects_no_steps():
    with pytest.raises(ValueError):
        bench_fmu.run(n_steps=0)


def test_mavlink_round_trip_and_codec():
    res = bench_mavlink.run(n_round_trips=30, n_codec=100)
    rtt = res["rtt"]
    assert rtt["n"] == 30 and rtt["child_exit"] == 0  # the endpoint stopped on POWEROFF
    assert ordered(rtt, "_ms") and positive(rtt["p50_ms"]) and positive(rtt["mean_ms"])
    for msg in ("odometry", "hil_actuator_controls"):
        c = res["codec"][msg]
        assert positive(c["pack_us"]) and positive(c["parse_us"]) and c["bytes"] > 0


def test_nmpc_section_has_targets():
    res = bm.nmpc(n_samples=4, include_jit=False)
    assert ordered(res["nmpc_rti"], "_ms") and ordered(res["nmpc_ipopt"], "_ms")
    check_targets(res["targets"])
    assert set(res["targets"]) == {"rti_p99_ms", "ipopt_over_rti_p99", "np20_rti_p99_ms",
                                   "np20_rti_cpu_p99_ms", "np20_ipopt_over_rti_p99"}
    assert res["targets"]["rti_p99_ms"]["target"] == 2.0
    assert res["targets"]["np20_rti_p99_ms"]["target"] == 0.5  # issue 15, target 8
    assert res["targets"]["np20_ipopt_over_rti_p99"]["target"] == 20.0


def test_scenario_copy_loads_from_elsewhere(tmp_path):
    path = bench_loop.scenario_copy(bench_loop.SCENARIOS["case1"], tmp_path,
                                    clock="realtime", duration=2.5)
    s = load_scenario(path)
    assert s.clock == "realtime" and s.duration == 2.5 and s.plant.binding.exists()


def test_lockstep_short_case1():
    res = bench_loop.lockstep(duration=1.0, cases=("case1",), window_s=0.4)
    c = res["case1"]
    assert c["sim_s"] == pytest.approx(1.0)
    assert positive(c["wall_s"]) and positive(c["realtime_factor"])
    assert set(c["mse"]) >= {"x", "y", "psi"}
    assert all(math.isfinite(v) and v >= 0 for v in c["mse"].values())
    assert c["solve_ms"]["p50"] <= c["solve_ms"]["p99"]
    assert res["paper_dmpc"]["case1"] == {"x": 0.3986, "y": 0.0339, "psi": 0.0049}
    w = c["rtf_windows"]
    assert w["windows"] >= 2 and w["steps"] == 200 and 0 < w["min"] <= w["max"]
    check_targets(res["targets"])


def test_case1_limit_and_overhead_from_a_short_log(tmp_path):
    src = bench_loop.scenario_copy(bench_loop.SCENARIOS["case1"], tmp_path, "lockstep", 2.0)
    result, _ = bench_loop._run(src, tmp_path / "run")
    log = Path(result["log"])
    over = bench_loop.controller_overhead_ms(log)
    assert over["samples"] == 20  # every sample answered, its solve_ms in the log
    assert over["p50"] <= over["p99"] and over["latency_p50"] > over["solve_p50"] > 0
    lim = bench_loop.physical_limit(result, log, 5e-6, 20e-6)
    assert lim["fmu_steps"] == 400 and lim["samples"] == 20
    assert lim["fmu_s"] == pytest.approx(400 * 5e-6)
    assert lim["round_trips_s"] == pytest.approx(20 * 20e-6)
    assert lim["wall_s"] == pytest.approx(lim["fmu_s"] + lim["solve_s"] + lim["round_trips_s"])
    assert lim["realtime_factor"] == pytest.approx(2.0 / lim["wall_s"])
    turn = bench_loop.plant_turn_ms(log)
    assert turn["samples"] == 19  # every sample after an applied command
    assert 0 < turn["turn"]["p50"] <= turn["turn"]["p99"]
    assert 0 < turn["answer_to_applied"]["p50"] <= turn["answer_to_applied"]["p99"]
    assert 0 < bench_loop.udp_round_trip_s(n=50) < 1.0


def test_log_write_and_read_sections(tmp_path):
    from benchmarks import bench_log

    msgs = [("/plant/state", "s", i * 0.005, {"t": i * 0.005, "signals": {"x": i * 0.1}})
            for i in range(500)]
    w = bench_log.write_cost(msgs, tmp_path)
    assert w["messages"] == 500
    for k in ("fast_us_cpu", "library_us_cpu", "fast_us_wall", "library_us_wall"):
        assert w[k] >= 0
    from testbench.log.reader import read_log

    def content(name):  # wall_s is the clock's: the rest must match
        return [(m.topic, m.log_time_ns, {k: v for k, v in m.data.items() if k != "wall_s"})
                for m in read_log(tmp_path / name)]

    assert content("fast.mcap") == content("library.mcap") == [
        (t, round(lt * 1e9), d) for t, _, lt, d in msgs]
    import orjson

    r = bench_log.read_rate(tmp_path / "fast.mcap", [orjson.dumps(m[3]) for m in msgs])
    assert r["messages"] == 500 and r["per_s_cpu"] > 0


def test_realtime_short_case1():
    res = bench_loop.realtime(duration=1.0)
    assert res["sim_s"] == pytest.approx(1.0) and positive(res["realtime_factor"])
    assert ordered(res["step_lateness_ms"])
    assert res["overruns"] >= 0 and 0 <= res["overrun_ratio"] <= 1
    assert res["latency_ms"]["p50"] <= res["latency_ms"]["p99"]
    w = res["rtf_windows"]
    assert w["window_s"] == 0.5 and w["windows"] >= 1 and 0 < w["min"] <= w["max"]
    check_targets(res["targets"])
    assert res["targets"]["realtime_factor"]["tolerance"] == 0.01


def test_main_only_writes_one_json_document(tmp_path, capsys):
    out = tmp_path / "bench.json"
    code = bm.main(["--quick", "--only", "mavlink_rtt,fmu_step", "--out", str(out)])
    stdout = capsys.readouterr().out
    doc = json.loads(stdout)  # stdout holds the JSON and nothing else
    assert code == 0 and json.loads(out.read_text()) == doc
    assert list(doc["section_s"]) == ["fmu_step", "mavlink_rtt"]  # the fixed order
    assert "nmpc" not in doc and doc["errors"] == []
    assert doc["machine"]["cpu_count"] >= 1 and doc["machine"]["python"]
    assert doc["command"].startswith("python -m benchmarks") and positive(doc["total_s"])
    # the host's speed before and after each section, and at the start
    assert set(doc["section_speed"]) == {"fmu_step", "mavlink_rtt"}
    for part in ("python_us", "numpy_us", "c_us"):
        assert doc["machine"]["speed_at_start"][part] > 0
        assert doc["section_speed"]["fmu_step"]["after"][part] > 0
    assert doc["section_speed"]["fmu_step"]["drift"] > 0


def test_speed_drift_is_the_largest_slow_down():
    from benchmarks import speed

    before = {"python_us": 10.0, "numpy_us": 20.0, "c_us": 5.0}
    assert speed.drift(before, before) == 1.0
    assert speed.drift(before, {"python_us": 10.0, "numpy_us": 50.0, "c_us": 4.0}) == 2.5


def test_parse_args_rejects_unknown_and_skips_realtime():
    with pytest.raises(SystemExit):
        bm.parse_args(["--only", "nope"])
    assert "realtime_case1" not in bm.parse_args(["--skip-realtime"]).sections
    default = bm.parse_args([]).sections
    assert bm.OPT_IN == {"soak", "campaign_dask"}
    assert default == [n for n in bm.SECTIONS if n not in bm.OPT_IN]
    assert bm.parse_args(["--only", "soak"]).sections == ["soak"]  # opt-in: ten minutes
    assert bm.parse_args(["--only", "campaign_dask"]).sections == ["campaign_dask"]


def test_json_safe_makes_strict_json():
    import numpy as np

    doc = bm.json_safe({"a": float("nan"), "b": [np.float64(1.5), np.bool_(True)], 3: math.inf})
    assert doc == {"a": None, "b": [1.5, True], "3": None}
    json.dumps(doc, allow_nan=False)


def test_supervised_side_by_side_short():
    from benchmarks import bench_supervised

    res = bench_supervised.run(pairs=1, duration=2.0)
    assert res["supervised"]["verdicts"] == res["in_process"]["verdicts"]
    assert res["supervised"]["realtime_factor"]["median"] > 0
    assert res["rtf_ratio_supervised_over_in_process"] > 0
    assert res["progress_store_ns_per_step"] >= 0
    assert set(res["targets"]) == {"rtf_ratio"}


def test_sample_cpu_pieces_and_the_round_trip_timeline():
    from benchmarks import bench_sample_cpu

    pieces = bench_sample_cpu.run(40)
    assert pieces["samples"] == 40 and pieces["solve"] > 0.0
    line = bench_sample_cpu.timeline(60, plant_work_us=0.0)
    gaps = {k: v for k, v in line.items() if isinstance(v, list)}
    assert len(gaps) == 8  # plant send ... answer taken, and the round trip minus the solve
    assert all(len(v) == 2 and v[0] == v[0] for v in gaps.values())  # median, p90; not NaN
    assert line["solve"][0] > 0.0 and line["round trip minus solve"][0] > 0.0
