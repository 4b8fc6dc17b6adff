"""testbench/campaign."""
