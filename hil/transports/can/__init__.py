"""hil/transports/can."""
