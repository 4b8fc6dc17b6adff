"""Local NED <-> geodetic (WGS-84 latitude, longitude, altitude above mean sea level).

Why flat earth: a HIL run covers metres to a few kilometres around one origin, where a local
tangent plane at the origin (the radii of curvature of the WGS-84 ellipsoid at the origin's
latitude) is accurate to centimetres per kilometre, invertible exactly, and cheap enough to
run every sample. Down is -altitude: `alt = origin.alt - z`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A = 6378137.0  # semi-major axis, m
WGS84_E2 = 6.69437999014e-3  # first eccentricity squared
# Earth's field at the origin, NED, gauss (about Zurich; the binding may give its own)
DEFAULT_MAG_NED = (0.216, 0.012, 0.424)


@dataclass(frozen=True)
class Origin:
    """The geodetic origin of the plant's local NED frame (from the binding)."""

    lat: float = 0.0  # deg
    lon: float = 0.0  # deg
    alt: float = 0.0  # m above mean sea level
    mag: tuple[float, float, float] = DEFAULT_MAG_NED  # NED field, gauss

    @property
    def radii(self) -> tuple[float, float]:
        """(meridian radius, prime-vertical radius x cos(lat)) in m per rad."""
        s = math.sin(math.radians(self.lat))
        w = 1.0 - WGS84_E2 * s * s
        r_n = WGS84_A * (1.0 - WGS84_E2) / (w * math.sqrt(w))
        r_e = WGS84_A / math.sqrt(w) * math.cos(math.radians(self.lat))
        return r_n, r_e


def to_geodetic(origin: Origin, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Local NED (m) -> (lat deg, lon deg, alt m AMSL)."""
    r_n, r_e = origin.radii
    return (origin.lat + math.degrees(x / r_n), origin.lon + math.degrees(y / r_e),
            origin.alt - z)


def to_local(origin: Origin, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt m AMSL) -> local NED (m); the inverse of `to_geodetic`."""
    r_n, r_e = origin.radii
    return (math.radians(lat - origin.lat) * r_n, math.radians(lon - origin.lon) * r_e,
            origin.alt - alt)
