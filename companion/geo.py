"""Frames: geodetic <-> local ENU (pymap3d), and the TrajAir runway frame.

The local frame is East/North in metres on the tangent plane at the airport
reference point, with altitude kept as MSL metres (not ENU 'up'): over a
12-km terminal area the Earth drops ~11 m below the tangent plane, and an
altitude that changes with distance would be wrong for separation and for
the pattern altitude. Heights are treated as ellipsoidal for the horizontal
conversion; the geoid offset does not move a point horizontally.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pymap3d

from .units import KM_M


_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3
SCALAR_NEWTON_STEPS = 6          # to 0.1 mm inside 50 km takes 3-4


def _ecef(phi: float, lam: float, h: float) -> tuple[float, float, float]:
    n = _WGS84_A / math.sqrt(1.0 - _WGS84_E2 * math.sin(phi) ** 2)
    return ((n + h) * math.cos(phi) * math.cos(lam), (n + h) * math.cos(phi) * math.sin(lam),
            (n * (1.0 - _WGS84_E2) + h) * math.sin(phi))


@dataclass(frozen=True)
class LocalFrame:
    """East/North metres about (lat0, lon0); z is altitude MSL in metres."""

    lat0_deg: float
    lon0_deg: float
    alt0_m: float

    def to_local(self, lat_deg, lon_deg, alt_m):
        """Geodetic (deg, deg, m MSL) -> (east m, north m, alt m MSL)."""
        if isinstance(lat_deg, float) and isinstance(lon_deg, float) and isinstance(alt_m, float):
            return self._to_local_scalar(lat_deg, lon_deg, alt_m)
        _check_finite("latitude/longitude/altitude", lat_deg, lon_deg, alt_m)
        e, n, _ = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m,
                                       self.lat0_deg, self.lon0_deg, self.alt0_m)
        return e, n, alt_m

    @functools.cached_property
    def _reference(self):
        """ECEF of the origin and the ENU rotation (sines, cosines)."""
        phi, lam = math.radians(self.lat0_deg), math.radians(self.lon0_deg)
        return (_ecef(phi, lam, self.alt0_m), math.sin(phi), math.cos(phi),
                math.sin(lam), math.cos(lam))

    def _to_local_scalar(self, lat_deg: float, lon_deg: float, alt_m: float):
        """The same WGS-84 geodetic -> ECEF -> ENU as pymap3d, for one point in
        plain floats: ~10x cheaper, for the SITL's per-tick state."""
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg) and math.isfinite(alt_m)):
            raise ValueError(f"latitude/longitude/altitude must be finite numbers, got "
                             f"{(lat_deg, lon_deg, alt_m)!r}")
        (x0, y0, z0), sp, cp, sl, cl = self._reference
        x, y, z = _ecef(math.radians(lat_deg), math.radians(lon_deg), alt_m)
        dx, dy, dz = x - x0, y - y0, z - z0
        east = -sl * dx + cl * dy
        north = -sp * cl * dx - sp * sl * dy + cp * dz
        return east, north, alt_m

    def to_geodetic(self, east_m, north_m, alt_m):
        """(east m, north m, alt m MSL) -> geodetic (deg, deg, m MSL).

        ENU 'up' of a point at a given altitude depends on its distance from
        the origin (Earth curvature): solve for it in fixed-point steps
        (millimetre-exact inside 50 km). One point in plain floats takes the
        scalar path, the same point to a tenth of a millimetre."""
        if isinstance(east_m, float) and isinstance(north_m, float) and isinstance(alt_m, float):
            return self._to_geodetic_scalar(east_m, north_m, alt_m)
        _check_finite("east/north/altitude", east_m, north_m, alt_m)
        east_m = np.asarray(east_m, dtype=float)
        north_m = np.asarray(north_m, dtype=float)
        alt_m = np.asarray(alt_m, dtype=float)
        up = (alt_m - self.alt0_m) - (east_m ** 2 + north_m ** 2) / (2.0 * 6371000.0)
        for _ in range(3):
            lat, lon, h = pymap3d.enu2geodetic(east_m, north_m, up,
                                               self.lat0_deg, self.lon0_deg, self.alt0_m)
            up = up + (alt_m - h)
        lat, lon, _ = pymap3d.enu2geodetic(east_m, north_m, up,
                                           self.lat0_deg, self.lon0_deg, self.alt0_m)
        if lat.ndim == 0:
            return float(lat), float(lon), float(alt_m)
        return lat, lon, alt_m

    def _to_geodetic_scalar(self, east_m: float, north_m: float, alt_m: float):
        """The inverse of `_to_local_scalar` for one point in plain floats
        (~100x cheaper than the pymap3d path: the SITL reports every
        kinematic aircraft's position every tick): latitude and longitude
        corrected by Newton steps on the local frame's own metres per
        degree until the point lands within a millimetre."""
        if not (math.isfinite(east_m) and math.isfinite(north_m) and math.isfinite(alt_m)):
            raise ValueError(f"east/north/altitude must be finite numbers, got "
                             f"{(east_m, north_m, alt_m)!r}")
        s2 = _WGS84_E2 * math.sin(math.radians(self.lat0_deg)) ** 2
        prime = _WGS84_A / math.sqrt(1.0 - s2)                        # prime-vertical radius
        m_per_lat = math.radians(1.0) * (prime * (1.0 - _WGS84_E2) / (1.0 - s2) + alt_m)   # meridian
        lat, lon = self.lat0_deg, self.lon0_deg
        de, dn = east_m, north_m
        for _ in range(SCALAR_NEWTON_STEPS):
            lat += dn / m_per_lat
            lon += de / (math.radians(1.0) * (prime + alt_m) * math.cos(math.radians(lat)))
            e, n, _ = self._to_local_scalar(lat, lon, alt_m)
            de, dn = east_m - e, north_m - n
            if abs(de) < 1e-4 and abs(dn) < 1e-4:
                break
        return lat, lon, alt_m


@dataclass(frozen=True)
class RunwayFrame:
    """A 2-D frame anchored at a runway threshold, +x along the runway.

    TrajAir's frame is one of these: origin at the runway-08 threshold, +x
    toward the runway-26 threshold, +y 90 deg counter-clockwise of +x, z up;
    all in km, z = altitude MSL. Used at the data boundary only.
    """

    origin_east_m: float
    origin_north_m: float
    x_bearing_rad: float  # compass bearing of +x

    def from_local(self, east_m, north_m, alt_m):
        """Local ENU metres -> runway-frame km (x, y, z)."""
        de = np.asarray(east_m, dtype=float) - self.origin_east_m
        dn = np.asarray(north_m, dtype=float) - self.origin_north_m
        s, c = math.sin(self.x_bearing_rad), math.cos(self.x_bearing_rad)
        x = de * s + dn * c           # along +x
        y = -de * c + dn * s          # 90 deg counter-clockwise (left of +x)
        return x / KM_M, y / KM_M, np.asarray(alt_m, dtype=float) / KM_M

    def to_local(self, x_km, y_km, z_km):
        """Runway-frame km -> local ENU metres (east, north, alt MSL)."""
        x = np.asarray(x_km, dtype=float) * KM_M
        y = np.asarray(y_km, dtype=float) * KM_M
        s, c = math.sin(self.x_bearing_rad), math.cos(self.x_bearing_rad)
        east = self.origin_east_m + x * s - y * c
        north = self.origin_north_m + x * c + y * s
        return east, north, np.asarray(z_km, dtype=float) * KM_M


def bearing(from_e, from_n, to_e, to_n):
    """Compass bearing (rad, [0, 2pi)) from one local point to another."""
    return np.arctan2(np.asarray(to_e) - from_e, np.asarray(to_n) - from_n) % (2 * math.pi)


def unit_vector(bearing_rad):
    """(east, north) unit vector of a compass bearing."""
    return np.array([math.sin(bearing_rad), math.cos(bearing_rad)])


def _check_finite(what, *values):
    for v in values:
        if not np.all(np.isfinite(np.asarray(v, dtype=float))):
            raise ValueError(f"{what} must be finite numbers, got {v!r}")


def wind_vector(from_bearing_rad: float, speed_mps: float) -> tuple[float, float]:
    """(east, north) velocity of the air for a wind reported, as pilots and
    METARs do, by the direction it blows *from*."""
    return (-speed_mps * math.sin(from_bearing_rad), -speed_mps * math.cos(from_bearing_rad))




def _radii(lat_deg: float) -> tuple[float, float]:
    """WGS-84 meridional and prime-vertical radii of curvature (m)."""
    w = 1.0 - _WGS84_E2 * math.sin(math.radians(lat_deg)) ** 2
    return _WGS84_A * (1.0 - _WGS84_E2) / w ** 1.5, _WGS84_A / math.sqrt(w)


def flat_displace(lat_deg: float, lon_deg: float, east_m: float, north_m: float):
    """The point (lat, lon deg) `east_m`/`north_m` metres from a given one:
    the inverse of flat_offset, for small displacements (GNSS noise)."""
    r_meridian, r_normal = _radii(lat_deg)
    lat = lat_deg + math.degrees(north_m / r_meridian)
    lon = lon_deg + math.degrees(east_m / (r_normal * math.cos(math.radians(0.5 * (lat + lat_deg)))))
    return lat, lon


def flat_offset(lat_deg: float, lon_deg: float, lat_ref_deg: float, lon_ref_deg: float):
    """(east, north) metres from a reference point to a nearby one on the
    WGS-84 ellipsoid, using the radii of curvature at the reference.

    For control loops that run 40 times a second, where an exact ENU
    conversion costs too much: the relative error is about distance / 6400 km
    (under 2 m at 10 km), far below what a loiter or a landing line needs."""
    r_meridian, r_normal = _radii(lat_ref_deg)
    north = math.radians(lat_deg - lat_ref_deg) * r_meridian
    east = math.radians(lon_deg - lon_ref_deg) * r_normal * math.cos(math.radians(0.5 * (lat_deg + lat_ref_deg)))
    return east, north
