"""The scenario's MAVLink link options: identities, the signing key file, the controller's
end of the link, and whether the traffic fits a serial line; checked before anything starts.

Scenario keys (read by the testbench's schema, checked here):

    [controller] link = "serial:/dev/ttyUSB1:921600"   # the controller's end, if not the plant's
    [link] signing_key = "mavlink.key"                  # a file of exactly 32 bytes
    [link.identity]
    controller = { system = 1, component = 191, type = "onboard_controller" }
    plant = { system = 1, component = 1 }
    [link.ground]                                       # ground stations (ground.py)
    require_armed = true

`type` is a MAV_TYPE, by name (lower case, without MAV_TYPE_) or number.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mav

from hil.errors import Problem
from hil.transports.base import LinkSpec
from hil.transports.mavlink import codec as mc
from hil.transports.mavlink import signing
from hil.transports.mavlink.ground_options import GroundOptions, check_ground
from hil.transports.mavlink.links.base import Address
from hil.transports.mavlink.peers import Identity

MAV_TYPES = {e.name.removeprefix("MAV_TYPE_").lower(): k
             for k, e in mav.enums["MAV_TYPE"].items() if not e.name.endswith("ENUM_END")}
DEFAULT_CONTROLLER = Identity(mc.PLANT_SYSTEM, mc.CONTROLLER_COMPONENT,
                              mav.MAV_TYPE_ONBOARD_CONTROLLER)
DEFAULT_PLANT = Identity(mc.PLANT_SYSTEM, mc.PLANT_COMPONENT)


@dataclass(frozen=True)
class LinkOptions:
    controller: Identity = DEFAULT_CONTROLLER
    plant: Identity = DEFAULT_PLANT
    signing_key: str = ""  # a file's absolute path; the secret itself is read when opened
    controller_link: str = ""
    ground: GroundOptions = GroundOptions()

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> LinkOptions:
        c, p = d.get("controller") or {}, d.get("plant") or {}
        return cls(Identity(c.get("system", 1), c.get("component", 191),
                            c.get("type", mav.MAV_TYPE_ONBOARD_CONTROLLER)),
                   Identity(p.get("system", 1), p.get("component", 1)),
                   d.get("signing_key", ""), d.get("controller_link", ""),
                   GroundOptions.from_dict(d.get("ground") or {}))

    @classmethod
    def from_address(cls, address: Address) -> LinkOptions:
        """What a controller's `--link` says (the query the testbench adds)."""
        o = address.option
        return cls(Identity(int(o("system", "1") or 1), int(o("component", "191") or 191),
                            int(o("type", str(mav.MAV_TYPE_ONBOARD_CONTROLLER)) or 0)),
                   Identity(int(o("plant_system", "1") or 1),
                            int(o("plant_component", "1") or 1)),
                   o("signing_key", "") or "")

    def key(self) -> bytes | None:
        return signing.read_key(self.signing_key) if self.signing_key else None

    def verifier(self) -> signing.Verifier | None:
        key = self.key()
        return signing.Verifier(key) if key is not None else None

    def query(self) -> dict[str, str]:
        """The options a controller must share, only where they differ from the defaults."""
        q: dict[str, str] = {}
        if self.signing_key:
            q["signing_key"] = self.signing_key
        c, d = self.controller, DEFAULT_CONTROLLER
        for name, mine, default in (("system", c.system, d.system),
                                    ("component", c.component, d.component),
                                    ("type", c.mav_type, d.mav_type),
                                    ("plant_system", self.plant.system, DEFAULT_PLANT.system),
                                    ("plant_component", self.plant.component,
                                     DEFAULT_PLANT.component)):
            if mine != default:
                q[name] = str(mine)
        return q

    def controller_address(self, plant_end: Address) -> str:
        """The `--link` the controller is given."""
        base = Address.parse(self.controller_link) if self.controller_link else plant_end
        return str(base.bare().with_options(**self.query()))


def _identity(spec: LinkSpec, name: str, raw: object, with_type: bool,
              problems: list[Problem]) -> dict[str, int]:
    key = f"link.identity.{name}"
    if not isinstance(raw, dict):
        problems.append(Problem(spec.file, key, raw, "a table such as { system = 1, "
                                "component = 191" + (', type = "onboard_controller" }'
                                                     if with_type else " }")))
        return {}
    allowed = {"system", "component", "type"} if with_type else {"system", "component"}
    out: dict[str, int] = {}
    for k, v in raw.items():
        if k not in allowed:
            problems.append(Problem(spec.file, f"{key}.{k}", v, f"one of {sorted(allowed)}"))
        elif k == "type":
            t = MAV_TYPES.get(v) if isinstance(v, str) else v
            if not isinstance(t, int) or isinstance(t, bool) or t not in mav.enums["MAV_TYPE"]:
                problems.append(Problem(spec.file, f"{key}.type", v, "a MAV_TYPE by name "
                                        "(e.g. 'onboard_controller', 'gcs') or number"))
            else:
                out["type"] = t
        elif not isinstance(v, int) or isinstance(v, bool) or not 1 <= v <= 255:
            problems.append(Problem(spec.file, f"{key}.{k}", v, "an integer 1..255"))
        else:
            out[k] = v
    return out


def check_link(spec: LinkSpec) -> tuple[list[Problem], dict]:
    """Every problem of the scenario's link options, and the options for `open_plant`."""
    problems: list[Problem] = []
    out: dict[str, Any] = {}
    ident = spec.identity or {}
    for name in ident:
        if name not in ("controller", "plant"):
            problems.append(Problem(spec.file, f"link.identity.{name}", ident[name],
                                    "one of ['controller', 'plant']"))
    if "controller" in ident:
        out["controller"] = _identity(spec, "controller", ident["controller"], True, problems)
    if "plant" in ident:
        out["plant"] = _identity(spec, "plant", ident["plant"], False, problems)
    c = {**{"system": 1, "component": 191}, **out.get("controller", {})}
    p = {**{"system": 1, "component": 1}, **out.get("plant", {})}
    if (c["system"], c["component"]) == (p["system"], p["component"]):
        problems.append(Problem(spec.file, "link.identity", f"{c['system']}/{c['component']}",
                                "a controller identity other than the plant's"))
    out.update(check_ground(spec, problems))
    if spec.signing_key is not None:
        bad = signing.key_problem(spec.signing_key)
        if bad is None:
            out["signing_key"] = str(Path(spec.signing_key).resolve())
        else:
            problems.append(Problem(spec.file, "link.signing_key", f"{spec.signing_key} "
                                    f"({bad})", f"a file of exactly {signing.KEY_BYTES} bytes "
                                    "(the MAVLink 2 secret key)"))
    if spec.controller_link:
        try:
            far = Address.parse(spec.controller_link)
        except ValueError as exc:
            problems.append(Problem(spec.file, "controller.link", spec.controller_link,
                                    str(exc).partition(": expected ")[2] or str(exc)))
        else:
            if far.options:
                problems.append(Problem(spec.file, "controller.link", spec.controller_link,
                                        "an address without options (the testbench adds "
                                        "them)"))
            out["controller_link"] = str(far)
    from hil.transports.mavlink.links.checks import check_addresses

    problems += check_addresses(spec, out)
    return problems, out
