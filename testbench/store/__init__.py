"""Results across runs and campaigns: the DuckDB store (`hilbench results`) and the metric
comparison of two runs or campaigns (`hilbench compare`)."""
