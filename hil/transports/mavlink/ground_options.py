"""`[link.ground]`: the options and their checks, apart from the ground station itself.

Why its own module: the scenario loader and every MAVLink controller's endpoint read the
link options (`options.py`), but only the plant side runs a ground station; keeping these
here spares a controller's start the import of `ground.py` and what it pulls in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from hil.errors import Problem
from hil.transports.base import LinkSpec
from hil.transports.mavlink.params import NAME_BYTES

KEYS = ("require_armed", "control", "parameters", "offboard")


@dataclass(frozen=True)
class GroundOptions:
    require_armed: bool = False
    control: bool = True
    parameters: tuple[str, ...] | None = None  # None: every tunable binding parameter
    offboard: bool = False

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GroundOptions:
        p = d.get("parameters")
        return cls(bool(d.get("require_armed", False)), bool(d.get("control", True)),
                   tuple(p) if p is not None else None, bool(d.get("offboard", False)))


def check_ground(spec: LinkSpec, problems: list[Problem]) -> dict[str, Any]:
    """`[link.ground]`: every problem (file, key, value, expected), and the options as
    {"ground": {...}} (nothing when the scenario has no such table)."""
    raw, out = spec.ground or {}, dict[str, Any]()
    for k, v in raw.items():
        key = f"link.ground.{k}"
        if k not in KEYS:
            problems.append(Problem(spec.file, key, v, f"one of {list(KEYS)}"))
        elif k in ("require_armed", "control", "offboard"):
            if not isinstance(v, bool):
                problems.append(Problem(spec.file, key, v, "true or false"))
            else:
                out[k] = v
        elif not isinstance(v, list) or not all(isinstance(n, str) for n in v):
            problems.append(Problem(spec.file, key, v, "a list of the binding's parameter "
                                    "names"))
        else:
            for i, name in enumerate(v):
                if name not in spec.parameters:
                    problems.append(Problem(spec.file, f"{key}[{i}]", name, "a parameter of "
                                            f"the binding: {sorted(spec.parameters)}"))
                elif len(name.encode()) > NAME_BYTES:
                    problems.append(Problem(spec.file, f"{key}[{i}]", name, f"a name of at "
                                            f"most {NAME_BYTES} bytes (PARAM_VALUE.param_id)"))
            out[k] = list(dict.fromkeys(v))
    return {"ground": out} if raw else {}
