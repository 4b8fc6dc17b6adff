"""Sensor readings derived from the plant's state, for the quantities the plant does not give.

Why derived: a plant model rarely has an accelerometer or a barometer, but HIL_SENSOR and
HIL_STATE_QUATERNION carry them. What a sensor reads follows from the state: the
accelerometer is the specific force in body FRD (the NED acceleration minus gravity, rotated
into the body; at rest it reads -g on z), the gyro is the body rates, the magnetometer is the
origin's NED field rotated into the body, the barometer is the ISA standard atmosphere at
the altitude. The acceleration is the change of NED velocity between two samples (the
previous sample's velocity is held), so the first sample reads as at rest. No noise: noise and
bias are sensor faults, the scenario's to add.
"""

from __future__ import annotations

from hil.transports.mavlink.messages.geodetic import Origin
from hil.transports.mavlink.messages.vehicle import to_body

G = 9.80665  # standard gravity, m/s^2
P0_HPA, T0_C, LAPSE = 1013.25, 15.0, 0.0065  # ISA sea level and lapse rate (K/m)


def isa(alt: float) -> tuple[float, float]:
    """(pressure hPa, temperature degC) of the ISA troposphere at `alt` m AMSL."""
    return P0_HPA * (1.0 - 2.25577e-5 * alt) ** 5.25588, T0_C - LAPSE * alt


class SensorModel:
    """Fills the sensor quantities of a sample (those no bound signal gives)."""

    def __init__(self, origin: Origin) -> None:
        self.origin = origin
        self._last: tuple[float, tuple[float, float, float]] | None = None

    def fill(self, t: float, values: dict[str, float]) -> dict[str, float]:
        """`values` (a completed vehicle state) with accelerometer, magnetometer and
        barometer quantities added where missing; the gyro is `p q r` itself."""
        angles = (values.get("phi", 0.0), values.get("theta", 0.0), values.get("psi", 0.0))
        v_ned = (values.get("vn", 0.0), values.get("ve", 0.0), values.get("vd", 0.0))
        acc = [0.0, 0.0, 0.0]
        if self._last is not None and t > self._last[0]:
            dt = t - self._last[0]
            acc = [(a - b) / dt for a, b in zip(v_ned, self._last[1], strict=True)]
        self._last = (t, v_ned)
        f = to_body(angles, (acc[0], acc[1], acc[2] - G))
        m = to_body(angles, self.origin.mag)
        alt = values.get("alt", self.origin.alt - values.get("z", 0.0))
        pressure, temperature = isa(alt)
        for name, value in (("acc_x", f[0]), ("acc_y", f[1]), ("acc_z", f[2]),
                            ("mag_x", m[0]), ("mag_y", m[1]), ("mag_z", m[2]),
                            ("abs_pressure", pressure), ("diff_pressure", 0.0),
                            ("pressure_alt", alt), ("temperature", temperature)):
            values.setdefault(name, value)
        return values
