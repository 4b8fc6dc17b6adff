"""Checks of a scenario's MAVLink addresses before anything starts: a serial device that is
missing or busy, and traffic that does not fit the baud rate.

Why before: a run that cannot carry its samples at the line's rate would only show up as
deadline misses after minutes; a missing device would be an error verdict after the FMU has
loaded. Both are the scenario's mistake (exit 2, naming the key, the value and what fits).
"""

from __future__ import annotations

import os
import stat
from typing import Any

from hil.errors import Problem
from hil.transports.base import LinkSpec
from hil.transports.mavlink.links.base import BITS_PER_BYTE, Address


def frame_bytes(signed: bool) -> dict[str, int]:
    """Bytes on the wire of what the plant sends each sample (ODOMETRY), the heartbeat,
    and the controller's least answer (HIL_ACTUATOR_CONTROLS); 13 more each when signed."""
    from hil.transports.mavlink import codec as mc

    codec = mc.MavlinkCodec(1, 1)
    extra = 13 if signed else 0
    state = {k: 1.0 for k in ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q",
                              "r")}
    return {"sample": len(codec.encode(mc.odometry(1.0, state)).data) + extra,
            "heartbeat": len(codec.encode(mc.heartbeat("generic")).data) + extra,
            "command": len(codec.encode(mc.actuator_controls(1.0, [1.0] * 16)).data) + extra}


def device_problem(device: str) -> str | None:
    """Why `device` cannot be a serial port for this run (None: it can)."""
    try:
        st = os.stat(device)
    except OSError as exc:
        return f"an existing serial device ({exc.strerror})"
    if not stat.S_ISCHR(st.st_mode):
        return "a serial device (a character device such as /dev/ttyUSB0)"
    try:
        import serial
    except ImportError:
        return "pyserial installed (pip install pyserial)"
    try:
        port = serial.Serial(device, 9600, timeout=0, exclusive=True)
    except (serial.SerialException, OSError, ValueError) as exc:
        why = str(exc)
        if "lock" in why.lower() or "busy" in why.lower() or "Resource temporarily" in why:
            return f"a serial device no other process holds (busy: {why})"
        return f"a serial device this user can open ({why})"
    port.close()
    return None


def fit_problem(address: Address, spec: LinkSpec, signed: bool) -> str | None:
    """Whether one control period's frames fit the line, each direction on its own."""
    sizes = frame_bytes(signed)
    per_s = BITS_PER_BYTE / address.baud
    beats = sizes["heartbeat"] * spec.heartbeat_hz * spec.period
    to_ctl = (sizes["sample"] + beats) * per_s
    to_plant = (sizes["command"] + sizes["heartbeat"] * spec.period) * per_s
    worst = max(to_ctl, to_plant)
    if worst <= spec.period:
        return None
    need = int(max(sizes["sample"] + beats, sizes["command"]) * BITS_PER_BYTE / spec.period) + 1
    return (f"a baud rate the messages fit: each controller period ({spec.period} s) needs "
            f"{to_ctl * 1e3:.1f} ms on the wire to the controller (ODOMETRY {sizes['sample']} "
            f"bytes + heartbeats) and {to_plant * 1e3:.1f} ms to the plant, at "
            f"{BITS_PER_BYTE} bits per byte; at least {need} baud, or a longer period")


def check_addresses(spec: LinkSpec, opts: dict[str, Any]) -> list[Problem]:
    problems: list[Problem] = []
    signed = "signing_key" in opts
    ends = [("link.address", spec.address)]
    if opts.get("controller_link"):
        ends.append(("controller.link", opts["controller_link"]))
    for key, text in ends:
        if text == "auto":
            continue
        try:
            address = Address.parse(text)
        except ValueError:
            continue  # said already
        if address.scheme != "serial":
            continue
        bad = device_problem(address.device)
        if bad is not None:
            problems.append(Problem(spec.file, key, text, bad))
        bad = fit_problem(address, spec, signed) if key == "link.address" else None
        if bad is not None:
            problems.append(Problem(spec.file, key, text, bad))
    if opts.get("controller_link"):
        plant_end = "udp:127.0.0.1:0" if spec.address == "auto" else spec.address
        try:
            mine, far = Address.parse(plant_end), Address.parse(opts["controller_link"])
        except ValueError:
            return problems
        if mine.scheme != far.scheme or (mine.scheme == "serial" and mine.baud != far.baud):
            problems.append(Problem(spec.file, "controller.link", opts["controller_link"],
                                    f"the same kind of link as link.address = "
                                    f"'{spec.address}' (and the same baud rate)"))
    return problems
