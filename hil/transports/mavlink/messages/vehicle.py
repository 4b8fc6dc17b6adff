"""The vehicle-state vocabulary the MAVLink state messages are made of, and how one quantity
follows from others.

Why a vocabulary: the same plant state goes out in different messages with different frames
(ODOMETRY's body-frame velocity, LOCAL_POSITION_NED's earth-frame one, HIL_GPS's geodetic
position); a binding names its signals once, by quantity, and each message takes what it
needs, derived where the plant does not give it. The controller side derives the same way
back, so a controller bound to `u` gets it even from a link that carries only NED velocity.

Quantities (SI): `x y z` local NED position (m); `phi theta psi` ZYX Euler angles (rad);
`u v w` body FRD velocity (m/s); `vn ve vd` NED velocity (m/s); `p q r` body rates (rad/s);
`lat lon` (deg) and `alt` (m AMSL); sensors `acc_x acc_y acc_z` (specific force, body FRD,
m/s^2), `mag_x mag_y mag_z` (body, gauss), `abs_pressure diff_pressure` (hPa),
`pressure_alt` (m), `temperature` (degC).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from hil.transports.mavlink.messages.geodetic import Origin, to_geodetic, to_local

POSE = ("x", "y", "z", "phi", "theta", "psi")
BODY_VELOCITY = ("u", "v", "w")
NED_VELOCITY = ("vn", "ve", "vd")
RATES = ("p", "q", "r")
GEODETIC = ("lat", "lon", "alt")
SENSORS = ("acc_x", "acc_y", "acc_z", "mag_x", "mag_y", "mag_z", "abs_pressure",
           "diff_pressure", "pressure_alt", "temperature")
QUANTITIES = (*POSE, *BODY_VELOCITY, *NED_VELOCITY, *RATES, *GEODETIC, *SENSORS)
ANGLES = ("phi", "theta", "psi")


def rotation(phi: float, theta: float, psi: float) -> tuple[tuple[float, ...], ...]:
    """Body FRD -> local NED rotation matrix of ZYX Euler angles (rows)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return ((ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
            (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
            (-st, sf * ct, cf * ct))


def to_ned(angles: tuple[float, float, float], vec: tuple[float, float, float]
           ) -> tuple[float, float, float]:
    m = rotation(*angles)
    return (m[0][0] * vec[0] + m[0][1] * vec[1] + m[0][2] * vec[2],
            m[1][0] * vec[0] + m[1][1] * vec[1] + m[1][2] * vec[2],
            m[2][0] * vec[0] + m[2][1] * vec[1] + m[2][2] * vec[2])


def to_body(angles: tuple[float, float, float], vec: tuple[float, float, float]
            ) -> tuple[float, float, float]:
    m = rotation(*angles)
    return (m[0][0] * vec[0] + m[1][0] * vec[1] + m[2][0] * vec[2],
            m[0][1] * vec[0] + m[1][1] * vec[1] + m[2][1] * vec[2],
            m[0][2] * vec[0] + m[1][2] * vec[1] + m[2][2] * vec[2])


Rule = tuple[tuple[str, ...], tuple[str, ...], Callable[[Origin, list[float]], tuple]]

# (what a rule gives, what it needs, how): a rule applies when any of the first three of its
# needs is there (the vector it converts); a missing component counts as 0 (level angles,
# z = 0, the origin's lat/lon/alt)
RULES: tuple[Rule, ...] = (
    (NED_VELOCITY, (*BODY_VELOCITY, *ANGLES),
     lambda o, a: to_ned((a[3], a[4], a[5]), (a[0], a[1], a[2]))),
    (BODY_VELOCITY, (*NED_VELOCITY, *ANGLES),
     lambda o, a: to_body((a[3], a[4], a[5]), (a[0], a[1], a[2]))),
    (GEODETIC, ("x", "y", "z"), lambda o, a: to_geodetic(o, a[0], a[1], a[2])),
    (("x", "y", "z"), GEODETIC, lambda o, a: to_local(o, a[0], a[1], a[2])),
)


def _applies(needs: tuple[str, ...], have: set[str] | dict[str, float]) -> bool:
    return any(n in have for n in needs[:3])


def derivable(have: set[str]) -> set[str]:
    """Every quantity that follows from `have` by the rules (load-time: where a signal
    travels, and whether a controller can get it back)."""
    out = set(have)
    changed = True
    while changed:
        changed = False
        for gives, needs, _ in RULES:
            if _applies(needs, out) and not all(g in out for g in gives):
                out.update(gives)
                changed = True
    return out


def needs_derivation(given: set[str], needed: set[str]) -> bool:
    """Whether a rule applies to `given` and gives something `needed` lacks (the default
    ODOMETRY path derives nothing, so it costs nothing)."""
    missing = needed - given
    return any(_applies(needs, given) and missing & set(gives) for gives, needs, _ in RULES)


def complete(values: dict[str, float], origin: Origin) -> dict[str, float]:
    """`values` with every quantity the rules can derive added (given ones are kept)."""
    default = {"lat": origin.lat, "lon": origin.lon, "alt": origin.alt}
    for gives, needs, fn in RULES:
        if all(g in values for g in gives) or not _applies(needs, values):
            continue
        got = fn(origin, [values.get(n, default.get(n, 0.0)) for n in needs])
        for g, v in zip(gives, got, strict=True):
            values.setdefault(g, v)
    return values
