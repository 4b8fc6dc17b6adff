"""hil/transports/mavlink."""
