"""Traffic altitudes on the ownship's own datum.

ADSB_VEHICLE says what kind of altitude it carries, and ArduPilot passes it
on as the receiver gave it: PRESSURE_QNH (in practice a transponder's
pressure altitude, on 1013.25 hPa: ISA height of the static pressure) or
GEOMETRIC (GNSS height above the WGS-84 ellipsoid). The ownship's altitude
is MSL (the autopilot's AMSL). The two differ from it by the day's pressure
(about 8 m per hPa of QNH away from 1013.25: 140 m at 1030 hPa) and by the
geoid height (-34 m at KBTP), against an NMAC of 30 m. So each report is
moved by what the ownship's own instruments show between the same two
datums: its static pressure (SCALED_PRESSURE) against its MSL altitude for
a pressure altitude, its GNSS ellipsoid height (GPS_RAW_INT alt_ellipsoid)
against it for a geometric one. Until the ownship has said, taken as MSL.
"""
from __future__ import annotations

import math

from ..units import pressure_altitude

SMOOTHING = 0.1          # of each new difference (a baro's noise is metres from sample to sample)


class AltitudeDatum:
    def __init__(self):
        self.pressure_offset: float | None = None    # m: own MSL - own pressure altitude
        self.geoid_height: float | None = None       # m: own ellipsoid height - own MSL

    @staticmethod
    def _blend(old: float | None, new: float) -> float:
        return new if old is None else old + SMOOTHING * (new - old)

    def on_pressure(self, press_abs_hpa: float, own_msl: float | None) -> None:
        if own_msl is None or not (math.isfinite(press_abs_hpa) and 100.0 < press_abs_hpa < 1200.0):
            return
        self.pressure_offset = self._blend(self.pressure_offset, own_msl - pressure_altitude(press_abs_hpa))

    def on_gps(self, alt_msl: float, alt_ellipsoid: float) -> None:
        if alt_ellipsoid == 0.0 or not (math.isfinite(alt_msl) and math.isfinite(alt_ellipsoid)):
            return                    # a GPS that gives no ellipsoid height sends 0
        self.geoid_height = self._blend(self.geoid_height, alt_ellipsoid - alt_msl)

    def to_msl(self, alt: float, geometric: bool) -> float:
        """A report's altitude (m, of its kind) as MSL on the ownship's datum."""
        if geometric:
            return alt - (self.geoid_height or 0.0)
        return alt + (self.pressure_offset or 0.0)
