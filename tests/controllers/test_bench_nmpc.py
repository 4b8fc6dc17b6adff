"""The NMPC benchmark runs and returns a JSON-able summary (timings are not asserted)."""

import json

from benchmarks.bench_nmpc import run


def test_bench_smoke() -> None:
    out = run(n_samples=15, seed=1, include_jit=False, wait_build=False)
    json.dumps(out)
    for key in ("nmpc_rti", "nmpc_ipopt"):
        assert set(out[key]) == {"p50_ms", "p99_ms", "max_ms"}
    assert out["ipopt_over_rti_p99"] > 0.0 and out["ipopt_over_rti_p50"] > 0.0
    assert out["rti_failures"] == 0 and out["ipopt_failures"] == 0
    np20 = out["np20"]
    for key in ("rti_kkt", "rti_hpipm", "ipopt"):
        assert set(np20[key]) == {f"{c}{q}_ms" for c in ("", "cpu_") for q in ("p50", "p99",
                                                                             "max")}
    assert np20["failures"] == {"kkt": 0, "hpipm": 0, "ipopt": 0}
    assert np20["max_abs_u_kkt_minus_hpipm"] < 1e-5 and np20["ipopt_over_rti_p99"] > 0.0
