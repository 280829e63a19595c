"""Unit conversions: the one place aviation units meet SI.

Inside the code everything is SI (m, s, rad, m/s). Aviation units (ft, kt,
ft/min, nm, deg) appear only at the edges: config files, MAVLink fields,
TrajAir files and what a person reads. Headings are compass bearings
(0 = north, clockwise positive) in radians.
"""
from __future__ import annotations

import math

import numpy as np

FT_M = 0.3048
KT_MPS = 1852.0 / 3600.0
FPM_MPS = FT_M / 60.0
NM_M = 1852.0
KM_M = 1000.0
G = 9.80665


def ft_to_m(ft):
    return ft * FT_M


def m_to_ft(m):
    return m / FT_M


def kt_to_mps(kt):
    return kt * KT_MPS


def mps_to_kt(mps):
    return mps / KT_MPS


def fpm_to_mps(fpm):
    return fpm * FPM_MPS


def mps_to_fpm(mps):
    return mps / FPM_MPS


def nm_to_m(nm):
    return nm * NM_M


def m_to_nm(m):
    return m / NM_M


def km_to_m(km):
    return km * KM_M


def m_to_km(m):
    return m / KM_M


def deg_to_rad(deg):
    return np.deg2rad(deg) if isinstance(deg, np.ndarray) else math.radians(deg)


def rad_to_deg(rad):
    return np.rad2deg(rad) if isinstance(rad, np.ndarray) else math.degrees(rad)


def wrap_pi(angle):
    """Wrap an angle (rad) to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def wrap_2pi(angle):
    """Wrap an angle (rad) to [0, 2*pi)."""
    return angle % (2.0 * math.pi)


def heading_deg(rad: float) -> float:
    """Compass heading in degrees [0, 360) for a person to read."""
    return math.degrees(wrap_2pi(rad))


# -- the air: ISA troposphere ------------------------------------------------------
_ISA_LAPSE = 2.25577e-5          # 1/m, (0.0065 K/m) / 288.15 K
_ISA_EXPONENT = 4.25588          # g / (R * lapse) - 1


def density_ratio(alt_m):
    """sigma = rho / rho0 of the ISA troposphere at `alt_m` m (pressure altitude ~ MSL)."""
    return (1.0 - _ISA_LAPSE * np.asarray(alt_m, dtype=float)) ** _ISA_EXPONENT


STANDARD_HPA = 1013.25           # the pressure altitude's datum (what a transponder reports)


def pressure_hpa(alt_m: float, sea_level_hpa: float = STANDARD_HPA) -> float:
    """Static pressure at `alt_m` m above the level where it is `sea_level_hpa`
    (ISA lapse: with the day's QNH, at an altitude above mean sea level)."""
    return sea_level_hpa * (1.0 - _ISA_LAPSE * alt_m) ** (_ISA_EXPONENT + 1.0)


def pressure_altitude(p_hpa: float) -> float:
    """m: the ISA altitude of a static pressure (on 1013.25 hPa)."""
    return (1.0 - (p_hpa / STANDARD_HPA) ** (1.0 / (_ISA_EXPONENT + 1.0))) / _ISA_LAPSE


def tas_to_eas(tas, alt_m):
    """True airspeed -> equivalent airspeed (what ArduPlane's airspeed targets and a
    light aircraft's airspeed indicator mean; EAS ~ CAS below ~200 kt)."""
    out = tas * np.sqrt(density_ratio(alt_m))
    return float(out) if np.ndim(out) == 0 else out


def eas_to_tas(eas, alt_m):
    out = eas / np.sqrt(density_ratio(alt_m))
    return float(out) if np.ndim(out) == 0 else out


def isa_density_ratio(altitude_m):
    """sigma = rho / rho0 of the ISA troposphere at a (pressure) altitude."""
    return (1.0 - 2.25577e-5 * altitude_m) ** 4.2559
