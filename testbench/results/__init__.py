"""testbench/results."""
