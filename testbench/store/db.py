"""The results store: every run and campaign added, in one DuckDB file, for SQL across them.

Why DuckDB: one file, no server, SQL with JSON functions, and it reads the Parquet that
`hilbench export` writes (`SELECT * FROM 'export/plant.state.parquet'`), so a question across
campaigns and one into a run's signals are asked in the same place.

Tables (the columns of `runs` named after metrics are the metric table's columns,
`testbench.results.criteria.METRICS`; a metric added there becomes a column on the next add):
- `runs`: one row per run folder (`run_dir`, absolute; the key), its campaign (`campaign_dir`,
  `campaign`, `case_id`, `axes` as JSON text; null for a lone run), `scenario`, `verdict`,
  `reasons` (JSON text), `seed`, `clock`, `transport`, `sim_s`, every metric column, `added`
  (when it was added) and `result` (the whole result.json, JSON text);
- `metrics`: every number of a run's `metrics` block, long: `run_dir`, `path` (dotted, as in
  result.json: `tracking.mse.z`), `value`;
- `campaigns`: one row per campaign folder (`campaign_dir`, the key), `name`, `description`,
  `file`, `hilbench`, `created`, `wall_s`, `cases`, `passed`, `counts` and `axes` (JSON text).
Adding is idempotent: a folder added again replaces its rows (a campaign's, all its cases'),
so the store holds each folder's latest result once.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import duckdb
import pyarrow as pa

from testbench.results.criteria import METRICS, key_metrics
from testbench.store.collect import Campaign, Run, StoreError

DEFAULT_STORE = Path("runs") / "results.duckdb"
STORE_ENV = "HILBENCH_RESULTS"

_RUN_COLUMNS: dict[str, pa.DataType] = {
    "run_dir": pa.string(), "campaign_dir": pa.string(), "campaign": pa.string(),
    "case_id": pa.string(), "axes": pa.string(), "scenario": pa.string(),
    "verdict": pa.string(), "reasons": pa.string(), "seed": pa.int64(), "clock": pa.string(),
    "transport": pa.string(), "sim_s": pa.float64(),
    **{m.column: pa.float64() for m in METRICS},
    "added": pa.timestamp("us"), "result": pa.string(),
}
_SQL_TYPES = {pa.string(): "VARCHAR", pa.int64(): "BIGINT", pa.float64(): "DOUBLE",
              pa.timestamp("us"): "TIMESTAMP", pa.bool_(): "BOOLEAN"}
_CAMPAIGN_COLUMNS: dict[str, pa.DataType] = {
    "campaign_dir": pa.string(), "name": pa.string(), "description": pa.string(),
    "file": pa.string(), "hilbench": pa.string(), "created": pa.string(),
    "wall_s": pa.float64(), "cases": pa.int64(), "passed": pa.bool_(), "counts": pa.string(),
    "axes": pa.string(), "added": pa.timestamp("us"),
}


def store_path(given: str | None) -> Path:
    """`--store`, else $HILBENCH_RESULTS, else runs/results.duckdb."""
    return Path(given or os.environ.get(STORE_ENV) or DEFAULT_STORE)


def connect(path: Path, read_only: bool = False) -> duckdb.DuckDBPyConnection:
    if read_only and not path.is_file():
        raise StoreError(f"{path}: no results store (add runs first: hilbench results add "
                         "DIR, or name one with --store)")
    try:
        if not read_only:
            path.parent.mkdir(parents=True, exist_ok=True)
        return duckdb.connect(str(path), read_only=read_only)
    except (duckdb.Error, OSError) as exc:
        raise StoreError(f"{path}: cannot open the results store ({_first_line(exc)})") from exc


def _first_line(exc: BaseException) -> str:
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]


def _ensure_schema(con: duckdb.DuckDBPyConnection) -> None:
    for table, cols, key in (("runs", _RUN_COLUMNS, "run_dir"),
                             ("campaigns", _CAMPAIGN_COLUMNS, "campaign_dir")):
        body = ", ".join(f'"{c}" {_SQL_TYPES[t]}' + (" PRIMARY KEY" if c == key else "")
                         for c, t in cols.items())
        con.execute(f"CREATE TABLE IF NOT EXISTS {table} ({body})")
        for c, t in cols.items():  # a metric added to the table since the store was made
            con.execute(f'ALTER TABLE {table} ADD COLUMN IF NOT EXISTS "{c}" {_SQL_TYPES[t]}')
    con.execute("CREATE TABLE IF NOT EXISTS metrics (run_dir VARCHAR, path VARCHAR, "
                "value DOUBLE)")


def _number(v: object) -> float | None:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v) if math.isfinite(v) else None


def numbers(tree: object, prefix: str = "") -> Iterator[tuple[str, float]]:
    """Every finite number in a nested dict, with its dotted path."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from numbers(v, f"{prefix}{k}" if not prefix else f"{prefix}.{k}")
    elif (x := _number(tree)) is not None:
        yield prefix, x


def _run_row(r: Run, campaign: Campaign | None, now: datetime) -> dict[str, Any]:
    res, case = r.result or {}, r.case or {}
    metrics = key_metrics(res) if res else dict(case.get("metrics") or {})
    seed = res.get("seed", case.get("seed"))
    return {
        "run_dir": str(r.dir), "campaign_dir": str(campaign.dir) if campaign else None,
        "campaign": campaign.summary.get("campaign") if campaign else None,
        "case_id": case.get("id"), "axes": json.dumps(case["axes"]) if "axes" in case else None,
        "scenario": res.get("scenario"), "verdict": case.get("verdict") or res.get("verdict"),
        "reasons": json.dumps(case.get("reasons", res.get("reasons", []))),
        "seed": seed if isinstance(seed, int) and not isinstance(seed, bool) else None,
        "clock": res.get("clock", case.get("clock")),
        "transport": (res.get("transport") or {}).get("kind"), "sim_s": _number(res.get("sim_s")),
        **{m.column: _number(metrics.get(m.column)) for m in METRICS},
        "added": now, "result": json.dumps(res) if res else None,
    }


def _campaign_row(c: Campaign, now: datetime) -> dict[str, Any]:
    s = c.summary
    return {"campaign_dir": str(c.dir), "name": s.get("campaign"),
            "description": s.get("description"), "file": s.get("file"),
            "hilbench": s.get("hilbench"), "created": s.get("created"),
            "wall_s": _number(s.get("wall_s")), "cases": len(c.runs),
            "passed": bool(s.get("passed")), "counts": json.dumps(s.get("counts") or {}),
            "axes": json.dumps(s.get("axes") or []), "added": now}


def _table(rows: list[dict[str, Any]], cols: dict[str, pa.DataType]) -> pa.Table:
    return pa.table({c: pa.array([r[c] for r in rows], t) for c, t in cols.items()})


def add(con: duckdb.DuckDBPyConnection, campaigns: list[Campaign], runs: list[Run]) -> dict:
    """Add (or replace) campaigns and lone runs in one transaction; counts of what changed."""
    _ensure_schema(con)
    now = datetime.now()
    pairs = [(r, c) for c in campaigns for r in c.runs] + [(r, None) for r in runs]
    new_runs = _table([_run_row(r, c, now) for r, c in pairs], _RUN_COLUMNS)
    new_camps = _table([_campaign_row(c, now) for c in campaigns], _CAMPAIGN_COLUMNS)
    longs = [(str(r.dir), p, v) for r, _ in pairs
             for p, v in numbers((r.result or {}).get("metrics"))]
    new_metrics = pa.table({"run_dir": pa.array([x[0] for x in longs], pa.string()),
                            "path": pa.array([x[1] for x in longs], pa.string()),
                            "value": pa.array([x[2] for x in longs], pa.float64())})
    con.register("new_runs", new_runs)
    con.register("new_campaigns", new_camps)
    con.register("new_metrics", new_metrics)
    try:
        con.execute("BEGIN TRANSACTION")
        replaced = con.execute("SELECT count(*) FROM runs WHERE run_dir IN (SELECT run_dir "
                               "FROM new_runs) OR campaign_dir IN (SELECT campaign_dir FROM "
                               "new_campaigns)").fetchone()
        con.execute("DELETE FROM metrics WHERE run_dir IN (SELECT run_dir FROM runs WHERE "
                    "campaign_dir IN (SELECT campaign_dir FROM new_campaigns)) OR run_dir IN "
                    "(SELECT run_dir FROM new_runs)")
        con.execute("DELETE FROM runs WHERE run_dir IN (SELECT run_dir FROM new_runs) OR "
                    "campaign_dir IN (SELECT campaign_dir FROM new_campaigns)")
        con.execute("DELETE FROM campaigns WHERE campaign_dir IN (SELECT campaign_dir FROM "
                    "new_campaigns)")
        con.execute("INSERT INTO runs BY NAME SELECT * FROM new_runs")
        con.execute("INSERT INTO campaigns BY NAME SELECT * FROM new_campaigns")
        con.execute("INSERT INTO metrics BY NAME SELECT * FROM new_metrics")
        total = con.execute("SELECT count(*) FROM runs").fetchone()
        con.execute("COMMIT")
    except duckdb.Error as exc:
        con.execute("ROLLBACK")
        raise StoreError(f"results store: {_first_line(exc)}") from exc
    finally:
        for name in ("new_runs", "new_campaigns", "new_metrics"):
            con.unregister(name)
    return {"runs": len(pairs), "campaigns": len(campaigns),
            "replaced": replaced[0] if replaced else 0, "total": total[0] if total else 0}


def query(con: duckdb.DuckDBPyConnection, sql: str) -> tuple[list[str], list[tuple]]:
    """Column names and rows of one SQL statement; a bad statement is a StoreError."""
    try:
        cur = con.execute(sql)
        if cur.description is None:
            return [], []
        return [d[0] for d in cur.description], cur.fetchall()
    except duckdb.Error as exc:
        raise StoreError(f"results query: {_first_line(exc)}") from exc
