"""hil/transports."""
