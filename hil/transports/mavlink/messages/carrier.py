"""The generic carrier: bound signals no standard message carries, by name, both directions.

DEBUG_FLOAT_ARRAY (default): one message per group and 58 signals, `name` = the group
("state" to the controller, "actuators" to the plant), `array_id` = the group's base (0 for
state, 256 for actuators) + the chunk index, `data` = the group's carried signals in binding
order (float32, padded with 0), `time_usec` = the sample's time. Both sides read the same
binding, so the order is the contract and no name travels.

NAMED_VALUE_FLOAT: one message per signal, `name` = the binding name (at most 10
characters), `time_boot_ms` = the sample's time in ms; simpler for tools that plot named
values, at one frame per signal. To the plant a NAMED_VALUE_FLOAT that names no carried
actuator is controller telemetry, as before.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

from pymavlink.dialects.v20 import common as mav

from hil.transports.mavlink import codec as mc

CARRIERS = ("DEBUG_FLOAT_ARRAY", "NAMED_VALUE_FLOAT")
PER_ARRAY = 58  # DEBUG_FLOAT_ARRAY.data
BASE = {"state": 0, "actuators": 256}
NAME_LEN = 10  # NAMED_VALUE_FLOAT.name, DEBUG_FLOAT_ARRAY.name


def encode(carrier: str, group: str, t: float, names: Sequence[str],
           values: Sequence[float]) -> Iterator:
    """The carrier messages of one group for the sample at `t`."""
    if carrier == "NAMED_VALUE_FLOAT":
        for name, value in zip(names, values, strict=True):
            yield mc.named_value(t, name, value)
        return
    for chunk in range(0, len(names), PER_ARRAY):
        data = [float(v) for v in values[chunk:chunk + PER_ARRAY]]
        data += [0.0] * (PER_ARRAY - len(data))
        yield mav.MAVLink_debug_float_array_message(
            mc.usec(t), group.encode(), BASE[group] + chunk // PER_ARRAY, data)


def decode(msg, group: str, names: Sequence[str]) -> dict[str, float]:
    """The values by binding name that one carrier message holds (empty if not ours)."""
    if msg.get_type() == "NAMED_VALUE_FLOAT":
        name = msg.name.decode() if isinstance(msg.name, bytes) else msg.name
        name = name.rstrip("\x00")
        return {name: msg.value} if name in names else {}
    chunk = msg.array_id - BASE[group]
    if not 0 <= chunk * PER_ARRAY < len(names):
        return {}
    part = names[chunk * PER_ARRAY:(chunk + 1) * PER_ARRAY]
    return dict(zip(part, msg.data[:len(part)], strict=True))
