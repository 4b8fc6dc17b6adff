"""testbench/log."""
