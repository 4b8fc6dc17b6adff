"""Exports of a run log: topics as tables (Parquet, CSV, pandas, polars) and link frames as
the transport's own files (.tlog, .asc, .blf). The Python API: `topic_table(log, topic)`
(a pyarrow Table) and `topic_frame(log, topic, "pandas" | "polars")` in
`testbench.export.tables`; the CLI's work in `testbench.export.files`."""
