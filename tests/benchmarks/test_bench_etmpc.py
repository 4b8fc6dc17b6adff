"""The ETMPC benchmark section's shape (its numbers are for `python -m benchmarks`)."""

from __future__ import annotations

from benchmarks import __main__ as bm
from benchmarks import bench_etmpc


def test_etmpc_section_reports_every_mode_and_the_targets():
    assert bm.SECTIONS["etmpc"] is bench_etmpc.run
    res = bench_etmpc.run(duration=3.0, seed=1)
    assert set(bench_etmpc.MODES) <= set(res)
    assert res["dmpc"]["event_ratio"] == 1.0 and res["dmpc"]["solve_total_over_dmpc"] == 1.0
    assert res["etmpc"]["events"] < res["etmpc"]["samples"] == 30
    for name in bench_etmpc.MODES:
        m = res[name]
        assert m["solve_ms_p50"] <= m["solve_ms_p99"]
        assert m["step_wall_total_s"] >= m["solve_total_s"] > 0
    assert set(res["targets"]) == {"eanmpc_np16_solve_p99_ms", "eanmpc_np16_solve_cpu_p99_ms",
                                   "trigger_check_us_p99", "trigger_check_cpu_us_p99"}
    assert all(set(t) == {"value", "target", "met"} for t in res["targets"].values())
