"""The MAVLink parameter protocol over the FMU's tunable parameters (the binding's
`[signals.parameters]`): PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET, each answered
with PARAM_VALUE (https://mavlink.io/en/services/parameter.html).

Why here and not in the loop: a ground station asks between two plant steps (the loop's
thread screens every frame as it arrives), so a value read is the FMU's current one and a
value set is applied before the next step, through the plant's own setter
(`PlantContext.write_parameters`). Every value travels as MAV_PARAM_TYPE_REAL32; a name is
the binding's parameter name (at most 16 bytes, checked when the scenario is loaded).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mav

from hil.binding_types import Signal

NAME_BYTES = 16  # PARAM_VALUE.param_id
REAL32 = mav.MAV_PARAM_TYPE_REAL32


def param_name(raw: Any) -> str:
    """A param_id as text (pymavlink hands bytes or str, NUL-padded)."""
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return str(raw).split("\x00", 1)[0]


class Params:
    """The parameters served, in binding order (their index is their position)."""

    def __init__(self, served: list[Signal], read: Callable[[list[str]], list[float]],
                 write: Callable[[dict[str, float]], None] | None) -> None:
        self.served = served
        self._by_name = {s.name: s for s in served}
        self._read, self._write = read, write
        self.sets = 0

    @property
    def names(self) -> list[str]:
        return [s.name for s in self.served]

    def value(self, sig: Signal) -> float:
        return float(self._read([sig.var])[0])

    def message(self, index: int):
        """PARAM_VALUE of the parameter at `index` (its current FMU value)."""
        sig = self.served[index]
        return mav.MAVLink_param_value_message(sig.name.encode(), self.value(sig), REAL32,
                                               len(self.served), index)

    def lookup(self, name: str, index: int) -> int | None:
        """The index PARAM_REQUEST_READ means: by name when index is -1 (the spec), else by
        index; None when the plant has no such parameter (then it says nothing)."""
        if index >= 0:
            return index if index < len(self.served) else None
        sig = self._by_name.get(name)
        return None if sig is None else self.served.index(sig)

    def set(self, name: str, value: float) -> tuple[int, float, float] | None:
        """Write a parameter: (index, old value, new value read back), or None when it is not
        served. A value that is not finite is not written (the answer says the old one)."""
        index = self.lookup(name, -1)
        if index is None:
            return None
        sig = self.served[index]
        old = self.value(sig)
        if self._write is not None and math.isfinite(value):
            self._write({sig.var: float(value)})
            self.sets += 1
        return index, old, self.value(sig)
