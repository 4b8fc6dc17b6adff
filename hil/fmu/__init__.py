"""hil/fmu."""
