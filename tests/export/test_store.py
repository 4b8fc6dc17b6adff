"""The results store (`hilbench results add/query`, DuckDB) and `hilbench compare`, on real
runs and real campaigns."""

from __future__ import annotations

import json
import shutil

import duckdb
import pytest

from .conftest import SCEN, hilbench, run, short_scenario


def _query(store, sql: str) -> list[dict]:
    p = hilbench("results", "query", sql, "--store", str(store), "--json")
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_add_runs_and_campaigns_idempotently(mavlink_run, can_run, campaigns, tmp_path) -> None:
    store = tmp_path / "r.duckdb"
    a, _ = campaigns
    p = hilbench("results", "add", str(mavlink_run), str(can_run), str(a), "--store", str(store))
    assert p.returncode == 0, p.stderr
    assert "added 5 run(s) (1 campaign(s)); replaced 0" in p.stdout
    p = hilbench("results", "add", str(a), str(mavlink_run), "--store", str(store))
    assert p.returncode == 0 and "replaced 4 already there; 5 run(s)" in p.stdout
    rows = _query(store, "SELECT scenario, campaign, case_id, verdict, transport, mse_z "
                         "FROM runs ORDER BY case_id NULLS FIRST, scenario")
    assert len(rows) == 5
    assert {r["transport"] for r in rows} == {"mavlink", "can"}
    assert [r["case_id"] for r in rows if r["campaign"] == "gate"] == [
        "edge", "uncertainty=0", "uncertainty=0.2"]
    rov = next(r for r in rows if r["transport"] == "can")
    assert rov["mse_z"] is not None and rov["campaign"] is None
    (camp,) = _query(store, "SELECT name, cases, passed FROM campaigns")
    assert camp == {"name": "gate", "cases": 3, "passed": True}
    dup = _query(store, "SELECT run_dir, count(*) AS n FROM metrics WHERE path = "
                        "'tracking.rmse_pos_m' GROUP BY run_dir HAVING n > 1")
    assert dup == []  # re-adding replaced the long metric rows too
    z = _query(store, "SELECT value FROM metrics WHERE path = 'tracking.mse.z'")
    assert len(z) == 1 and z[0]["value"] == pytest.approx(rov["mse_z"])


def test_query_prints_a_table_and_reads_exported_parquet(mavlink_run, tmp_path) -> None:
    store = tmp_path / "r.duckdb"
    assert hilbench("results", "add", str(mavlink_run), "--store", str(store)).returncode == 0
    p = hilbench("results", "query", "SELECT scenario, verdict, rmse_pos_m FROM runs",
                 "--store", str(store))
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0].split() == ["scenario", "verdict", "rmse_pos_m"]
    assert lines[2].split()[:2] == ["hovercraft-case1", "pass"] and lines[-1] == "(1 row)"
    out = tmp_path / "x"
    assert hilbench("export", str(mavlink_run / "log.mcap"), "--to", "parquet", "--out",
                    str(out)).returncode == 0
    (row,) = _query(store, f"SELECT count(*) AS n, max(t) AS t FROM "
                           f"'{out / 'plant.state.parquet'}'")
    assert row["t"] == pytest.approx(2.0) and row["n"] > 100
    con = duckdb.connect(str(store), read_only=True)  # the file is plain DuckDB
    assert con.execute("SELECT count(*) FROM runs").fetchone() == (1,)
    con.close()


def test_store_errors_are_one_line_exit_2(mavlink_run, tmp_path) -> None:
    store = tmp_path / "r.duckdb"
    p = hilbench("results", "query", "SELECT 1", "--store", str(store))
    assert p.returncode == 2 and "no results store" in p.stderr
    assert hilbench("results", "add", str(mavlink_run), "--store", str(store)).returncode == 0
    p = hilbench("results", "query", "SELEC * FROM runs", "--store", str(store))
    assert p.returncode == 2 and "syntax error" in p.stderr and "Traceback" not in p.stderr
    (tmp_path / "empty").mkdir()
    p = hilbench("results", "add", str(tmp_path / "empty"), "--store", str(store))
    assert p.returncode == 2 and "no run (result.json) or campaign" in p.stderr
    broken = tmp_path / "broken"
    shutil.copytree(mavlink_run, broken)
    (broken / "result.json").write_text("{not json")
    p = hilbench("results", "add", str(broken), "--store", str(store))
    assert p.returncode == 2 and "result.json: not valid JSON" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_add_finds_runs_below_a_folder(mavlink_run, can_run, campaigns, tmp_path) -> None:
    """`results add runs/` takes every run and campaign below it, a campaign's cases once."""
    root = tmp_path / "runs"
    shutil.copytree(mavlink_run, root / "h")
    shutil.copytree(can_run, root / "nested" / "r")
    shutil.copytree(campaigns[0], root / "camp")
    store = tmp_path / "r.duckdb"
    p = hilbench("results", "add", str(root), "--store", str(store))
    assert p.returncode == 0, p.stderr
    assert "added 5 run(s) (1 campaign(s))" in p.stdout
    rows = _query(store, "SELECT count(*) AS n, count(campaign) AS in_campaign FROM runs")
    assert rows == [{"n": 5, "in_campaign": 3}]


def test_default_store_path_and_env(mavlink_run, tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("HILBENCH_RESULTS", str(tmp_path / "env.duckdb"))
    assert hilbench("results", "add", str(mavlink_run)).returncode == 0
    assert (tmp_path / "env.duckdb").is_file()


def test_compare_same_run_passes(mavlink_run) -> None:
    p = hilbench("compare", str(mavlink_run), str(mavlink_run))
    assert p.returncode == 0, p.stdout + p.stderr
    assert "no regression" in p.stdout


def test_compare_runs_of_different_scenarios_says_what_differs(mavlink_run, tmp_path) -> None:
    b = run(short_scenario(SCEN / "hovercraft_case1.toml", tmp_path / "h.toml", 2.0,
                           **{"plant.parameters.uncertainty": 0.4}), tmp_path / "b")
    p = hilbench("compare", str(mavlink_run), str(b), "--json")
    doc = json.loads(p.stdout)
    assert any("plant.parameters.uncertainty: 0.1 -> 0.4" in n for n in doc["notes"])
    rmse = next(r for r in doc["rows"] if r["metric"] == "rmse_pos_m")
    assert rmse["tolerance"] == "5 %"  # judged by the scenario: gated by default
    assert rmse["delta"] == pytest.approx(rmse["b"] - rmse["a"])
    p = hilbench("compare", str(mavlink_run), str(b), "--tolerance", "rmse_pos_m=abs:0")
    assert p.returncode == (1 if rmse["delta"] > 0 else 0), p.stdout
    p = hilbench("compare", str(b), str(mavlink_run), "--tolerance", "rmse_pos_m=abs:0")
    assert p.returncode == (1 if rmse["delta"] < 0 else 0), p.stdout
    assert ("REGRESSION" in p.stdout) == (p.returncode == 1)


def test_compare_campaigns_matches_cases_and_fails_on_regression(campaigns) -> None:
    a, b = campaigns
    p = hilbench("compare", str(a), str(b))
    assert p.returncode == 1, p.stdout + p.stderr
    assert "REGRESSION edge: verdict pass -> fail" in p.stdout
    assert "link.impair.to_controller.loss: (none) -> 0.3" in p.stdout
    assert "3 case(s) compared" in p.stdout
    doc = json.loads(hilbench("compare", str(a), str(b), "--json").stdout)
    assert {r["case"] for r in doc["rows"]} == {"edge", "uncertainty=0", "uncertainty=0.2"}
    p = hilbench("compare", str(a), str(a))
    assert p.returncode == 0 and "no regression" in p.stdout
    # the loss makes tracking worse; with the verdict change it is the regressions' reason
    worse = [r for r in doc["rows"] if r["metric"] == "rmse_pos_m" and r["b"] > r["a"]]
    off = hilbench("compare", str(b), str(a), "--tolerance", "*=off")
    assert off.returncode == 0, off.stdout  # B -> A: only improvements, nothing gated
    assert worse or doc["regressions"]


@pytest.mark.parametrize(("args", "needle"), [
    (["--tolerance", "rmse=0.1"], "did you mean rmse_pos_m"),
    (["--tolerance", "rmse_pos_m=-1"], "expected a number >= 0"),
    (["--tolerance", "rmse_pos_m"], "expected METRIC=REL"),
])
def test_compare_bad_tolerance_exit_2(mavlink_run, args, needle) -> None:
    p = hilbench("compare", str(mavlink_run), str(mavlink_run), *args)
    assert p.returncode == 2 and needle in p.stderr, p.stderr


def test_compare_run_with_campaign_or_nothing_exit_2(mavlink_run, campaigns, tmp_path) -> None:
    p = hilbench("compare", str(mavlink_run), str(campaigns[0]))
    assert p.returncode == 2 and "A is a run and B a campaign" in p.stderr
    p = hilbench("compare", str(mavlink_run), str(tmp_path))
    assert p.returncode == 2 and "neither a run folder" in p.stderr
