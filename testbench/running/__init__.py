"""testbench/running."""
