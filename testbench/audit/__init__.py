"""testbench/audit."""
