"""The NMPC benchmark runs and returns a JSON-able summary (timings are not asserted)."""

import json

from benchmarks.bench_nmpc import run


def test_bench_smoke() -> None:
    out = run(n_samples=15, seed=1, include_jit=False)
    json.dumps(out)
    for key in ("nmpc_rti", "nmpc_ipopt"):
        assert set(out[key]) == {"p50_ms", "p99_ms", "max_ms"}
    assert out["ipopt_over_rti_p99"] > 0.0 and out["ipopt_over_rti_p50"] > 0.0
    assert out["rti_failures"] == 0 and out["ipopt_failures"] == 0
