"""Touchdown, landing roll and crash detection for an FDM that has none.

JSBSim bounces a 6000 ft/min impact 760 ft back into the air and carries on
(it has no crash model), so the SITL judges every ground contact
itself: the sink rate at first contact, attitude while on the ground, a
sustained load factor, and where the wheels touched (a runway, or not).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from companion import units
from companion.airspace.airport import Runway

from sitl.vehicle.aircraft_params import CrashLimits
from sitl.vehicle.jsbsim_fdm import FdmSample


@dataclass(frozen=True)
class Touchdown:
    t: float
    east: float
    north: float
    sink: float               # m/s at first contact
    cas: float                # m/s
    runway: str | None        # ident of the runway surface touched, None off-runway


@dataclass(frozen=True)
class Crash:
    t: float
    reason: str


def runway_under(runways: tuple[Runway, ...], east: float, north: float, margin: float,
                 heading: float = 0.0) -> str | None:
    """The runway whose surface (threshold to far threshold, full width, plus
    `margin`) contains the point, or None. Both directions of a strip share
    one surface: the one closer to `heading` (rad) is named."""
    under = []
    for rw in runways:
        if rw.holds(east, north, rw.width / 2 + margin, margin):
            under.append((abs(math.remainder(heading - rw.heading, 2 * math.pi)), rw.ident))
    return min(under)[1] if under else None


class GroundMonitor:
    """Fed one FdmSample (and its local position) per FDM step; reports the
    first touchdown of each landing, the stop, and a crash."""

    def __init__(self, limits: CrashLimits, runways: tuple[Runway, ...], cg_height: float,
                 on_ground: bool = False):
        self.limits = limits
        self.runways = runways
        self.cg_height = cg_height
        self.on_ground = on_ground
        self.touchdowns: list[Touchdown] = []
        self.crash: Crash | None = None
        self._last_climb = 0.0
        self._high_load = 0

    def update_load(self, nz: float, t: float) -> Crash | None:
        """A step seen only by its load factor (high above the ground)."""
        if self.crash is None:
            self._high_load = self._high_load + 1 if abs(nz) > self.limits.max_load_g else 0
            if self._high_load >= self.limits.max_load_steps:
                self.crash = Crash(t, f"structural load {nz:.1f} g sustained")
        return self.crash

    def update(self, s: FdmSample, east: float, north: float) -> Crash | None:
        if self.crash is not None:
            return self.crash
        if self.update_load(s.nz, s.t) is not None:
            return self.crash
        lim = self.limits
        contact = s.wow or s.agl < 0.5 * self.cg_height
        reason = None
        if contact and not self.on_ground:
            sink = max(-self._last_climb, 0.0)        # the contact step itself is already bounced
            surface = runway_under(self.runways, east, north, lim.runway_margin, s.yaw)
            self.touchdowns.append(Touchdown(s.t, east, north, sink, s.cas, surface))
            if sink > lim.max_sink:
                reason = (f"hard impact: {units.mps_to_fpm(sink):.0f} ft/min at contact "
                          f"(limit {units.mps_to_fpm(lim.max_sink):.0f})")
            elif surface is None:
                reason = f"ground contact off the runway at ({east:.0f}, {north:.0f}) m"
        if contact and reason is None:
            if abs(s.roll) > lim.max_bank:
                reason = f"wing strike: bank {math.degrees(s.roll):.0f} deg on the ground"
            elif s.pitch < lim.min_pitch:
                reason = f"nose/propeller strike: pitch {math.degrees(s.pitch):.0f} deg on the ground"
            elif s.pitch > lim.max_pitch:
                reason = f"tail strike: pitch {math.degrees(s.pitch):.0f} deg on the ground"
            elif s.groundspeed > 3.0 and runway_under(self.runways, east, north,
                                                      lim.runway_margin) is None:
                reason = f"ran off the runway at ({east:.0f}, {north:.0f}) m"
        if reason is None and s.agl < 0.2 * self.cg_height:
            reason = f"fuselage below the ground (CG {s.agl:.2f} m above it)"
        self.on_ground = contact
        self._last_climb = s.climb
        if reason is not None:
            self.crash = Crash(s.t, reason)
        return self.crash

    @property
    def last_touchdown(self) -> Touchdown | None:
        return self.touchdowns[-1] if self.touchdowns else None


def touchdown_summary(td: Touchdown | None) -> dict | None:
    if td is None:
        return None
    return {"t": round(td.t, 2), "east_m": round(td.east, 1), "north_m": round(td.north, 1),
            "sink_fpm": round(units.mps_to_fpm(td.sink), 0), "cas_kt": round(units.mps_to_kt(td.cas), 1),
            "runway": td.runway}

