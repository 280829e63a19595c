"""The ownship as the autopilot reports it, on the vehicle's clock.

GLOBAL_POSITION_INT gives where it is and how it moves over the ground,
ATTITUDE its nose and body rates, WIND (when the autopilot sends it) the
air it flies in. The planner's state is air-relative (heading and airspeed
through the air, the wind added in its motion model), so the state is
derived from the ground velocity minus the wind, and extrapolated from the
latest fix to the instant a decision is made for.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..track import TrackHistory
from ..geo import LocalFrame
from ..types import AircraftState

MAX_EXTRAPOLATION_S = 2.0       # by default a fix older than this gives no state (the ownship is stale)
# ArduPilot stamps GLOBAL_POSITION_INT with the time it sends it, whatever the position's own age
# ("we send stale data"): a position that stays put to the centimetre while the aircraft moves
# is a frozen one, aged from when it first came
FROZEN_SPEED_MPS = 5.0


@dataclass(frozen=True)
class Fix:
    """One GLOBAL_POSITION_INT in the local frame."""
    t: float                # s, vehicle clock (time_boot_ms)
    east: float             # m
    north: float
    alt: float              # m MSL
    ve: float               # m/s over the ground
    vn: float
    vu: float               # m/s up
    home_alt: float         # m MSL (alt - relative_alt)


@dataclass(frozen=True)
class Attitude:
    t: float
    roll: float             # rad
    pitch: float
    yaw: float              # rad, compass
    turn_rate: float        # rad/s, heading rate from the body rates


class Ownship:
    def __init__(self, frame: LocalFrame):
        self.frame = frame
        self.fix: Fix | None = None
        self.attitude: Attitude | None = None
        self.airspeed: float | None = None          # VFR_HUD (the autopilot's airspeed estimate)
        self.history = TrackHistory()
        self.position_trusted = True                # the autopilot's EKF has an absolute position
        self.frozen = 0                             # positions that came again unchanged while moving
        self._raw: tuple | None = None

    def on_position(self, t: float, lat: float, lon: float, alt: float, relative_alt: float,
                    vn: float, ve: float, vd: float) -> None:
        raw = (lat, lon, alt)
        if raw == self._raw and self.fix is not None and math.hypot(vn, ve) > FROZEN_SPEED_MPS:
            self.frozen += 1             # the same place again, said to be moving: keep its first time
            return
        self._raw = raw
        east, north, _ = self.frame.to_local(lat, lon, alt)
        self.fix = Fix(t, float(east), float(north), alt, ve, vn, -vd, alt - relative_alt)
        self.history.add(t, (east, north, alt))

    def on_attitude(self, t: float, roll: float, pitch: float, yaw: float, q: float, r: float) -> None:
        # Euler kinematics: the heading rate from the body rates (q, r)
        cos_pitch = max(math.cos(pitch), 0.1)
        turn = (q * math.sin(roll) + r * math.cos(roll)) / cos_pitch
        self.attitude = Attitude(t, roll, pitch, yaw % (2 * math.pi), turn)

    def reset(self) -> None:
        """The vehicle's clock went back (the autopilot rebooted): start over."""
        self.fix, self.attitude, self.airspeed = None, None, None
        self.history = TrackHistory()

    def age(self, t: float) -> float | None:
        """Vehicle s since the latest position (None: none, or the EKF has none it trusts)."""
        if self.fix is None or not self.position_trusted:
            return None
        return t - self.fix.t

    def state(self, t: float, wind_en=(0.0, 0.0), max_age_s: float = MAX_EXTRAPOLATION_S) -> AircraftState | None:
        """The ownship at vehicle time `t`: the latest fix moved on along its
        ground velocity, with the air-relative heading and airspeed (None
        when the fix is older than `max_age_s`)."""
        f = self.fix
        if f is None or not -0.5 <= t - f.t <= max_age_s or not self.position_trusted:
            return None
        dt = t - f.t
        ae, an = f.ve - wind_en[0], f.vn - wind_en[1]
        horizontal = math.hypot(ae, an)
        if horizontal > 5.0:
            heading = math.atan2(ae, an) % (2 * math.pi)
        elif self.attitude is not None:
            heading = self.attitude.yaw
        else:
            heading = math.atan2(f.ve, f.vn) % (2 * math.pi)
        airspeed = math.hypot(horizontal, f.vu)
        if airspeed < 1.0 and self.airspeed:
            airspeed = self.airspeed
        turn = self.attitude.turn_rate if self.attitude is not None else 0.0
        return AircraftState(t, f.east + f.ve * dt, f.north + f.vn * dt, f.alt + f.vu * dt,
                             heading, max(airspeed, 1.0), f.vu, turn)

    def track(self, t: float, state: AircraftState) -> np.ndarray:
        """The 1-Hz track ending at `state` (the social model's input)."""
        return self.history.resampled(t, state.position)
