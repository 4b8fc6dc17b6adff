"""testbench/scenario."""
