"""The ROV NMPC benchmark runs and returns a JSON-able summary (timings not asserted)."""

import json

from benchmarks.bench_rov_nmpc import run


def test_bench_smoke() -> None:
    out = run(n_samples=40, n_ipopt=10)
    json.dumps(out)
    assert set(out["nmpc_rti"]) == {"p50_ms", "p99_ms", "max_ms"}
    assert set(out["nmpc_ipopt"]) == {"p50_ms", "p99_ms", "max_ms"}
    assert out["rti_failures"] == 0
