"""Well clear, as DO-365 (the detect-and-avoid MOPS) defines it and NASA's
DAIDALUS implements it (WCV_TAUMOD), written afresh from the published
definition; the numbers are DAIDALUS's DO-365 configuration files.

A pair violates well clear when it does horizontally and vertically at once:
  horizontal: range <= DMOD, or (HMD <= DTHR and 0 <= tau_mod <= TTHR), with
              tau_mod = (DMOD^2 - r^2) / (r . r_dot) for a closing pair, and
              HMD the horizontal miss distance at the closest point ahead;
  vertical:   |dz| <= ZTHR, or 0 <= t_coa <= TCOA (time to co-altitude).
Inside the DAA terminal area (4.2 nmi around the field, below 2000 ft AGL)
the terminal-area values apply (1500 ft, 450 ft, no time term: a cylinder);
outside it the en-route ones (0.66 nmi, 450 ft, tau_mod 35 s).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..units import ft_to_m, nm_to_m
from .separation import SeparationVolume


@dataclass(frozen=True)
class WellClear:
    name: str
    dmod: float           # m
    dthr: float           # m, horizontal miss distance threshold (HMD)
    zthr: float           # m
    tthr: float = 0.0     # s, tau_mod threshold
    tcoa: float = 0.0     # s, time-to-co-altitude threshold

    def cylinder(self) -> SeparationVolume:
        """The volume as a cylinder (exact for the terminal-area values,
        which have no time term): what the self-play monitor counts."""
        return SeparationVolume(self.name, self.dmod, self.zthr)


EN_ROUTE = WellClear("wcv_en_route", nm_to_m(0.66), nm_to_m(0.66), ft_to_m(450), tthr=35.0)
TERMINAL = WellClear("wcv", ft_to_m(1500), ft_to_m(1500), ft_to_m(450))
TERMINAL_AREA_RADIUS_M = nm_to_m(4.2)
TERMINAL_AREA_HEIGHT_M = ft_to_m(2000)


def in_terminal_area(east, north, height_agl) -> np.ndarray:
    """Inside the DAA terminal area (positions relative to the field)."""
    return (np.hypot(east, north) <= TERMINAL_AREA_RADIUS_M) & (np.asarray(height_agl) <= TERMINAL_AREA_HEIGHT_M)


def violation(rel_pos: np.ndarray, rel_vel: np.ndarray, wc: WellClear) -> np.ndarray:
    """Where (..., 3) relative positions and velocities (intruder minus
    ownship, m and m/s) violate well clear; the result drops the last axis."""
    s = np.asarray(rel_pos, dtype=float)
    v = np.asarray(rel_vel, dtype=float)
    r2 = s[..., 0] ** 2 + s[..., 1] ** 2
    sv = s[..., 0] * v[..., 0] + s[..., 1] * v[..., 1]
    vv = v[..., 0] ** 2 + v[..., 1] ** 2
    horizontal = r2 <= wc.dmod ** 2
    if wc.tthr > 0:
        closing = sv < 0
        tau = np.where(closing, (wc.dmod ** 2 - r2) / np.where(closing, sv, -1.0), -1.0)
        t_cpa = np.where(vv > 1e-9, np.maximum(-sv / np.maximum(vv, 1e-9), 0.0), 0.0)
        hmd2 = r2 + 2 * sv * t_cpa + vv * t_cpa ** 2
        horizontal |= closing & (hmd2 <= wc.dthr ** 2) & (tau >= 0) & (tau <= wc.tthr)
    dz, vz = s[..., 2], v[..., 2]
    vertical = np.abs(dz) <= wc.zthr
    if wc.tcoa > 0:
        approaching = dz * vz < 0
        t_coa = np.where(approaching, -dz / np.where(approaching, vz, 1.0), -1.0)
        vertical |= approaching & (t_coa <= wc.tcoa)
    return horizontal & vertical
