"""Baseline: the pattern pilot with ArduPlane's ADS-B avoidance on top
(AP_Avoidance and ArduPlane's avoidance_adsb, as ArduPilot documents and
implements them; written afresh here, parameters in params/avoidance.toml
under ArduPilot's AVD_* names). What a pilot flying ArduPlane has today.

Every second (ArduPlane checks at 10 Hz; our worlds tick at 1 Hz):
  * each intruder heard within 5 s is a threat by linear projection of the
    relative motion: HIGH if its closest horizontal approach within F_TIME is
    under F_DIST_XY, LOW if within W_TIME under W_DIST_XY; then gated on the
    vertical: the vertical distance over the horizon (now if diverging, else
    at the horizon's end) above W_DIST_Z is no threat, above F_DIST_Z at most
    LOW. The most serious threat is the highest level, then the soonest;
  * the threat level rises at once and falls only after 2 s;
  * on HIGH, the fail action: climb if above the intruder, else descend
    while above RTL_ALTITUDE (ASCEND_OR_DESCEND), a heading perpendicular to
    the intruder's velocity, away from it (MOVE_HORIZONTALLY), or both
    (MOVE_PERPENDICULAR); REPORT does nothing;
  * **no action in the landing stage** (ArduPlane's FLIGHT_LAND: here the
    final and the rollout), nor below F_ALT_MIN;
  * when HIGH clears: the pilot's pattern resumes (recovery: resume AUTO).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.config import load_toml, params_path
from companion.types import AircraftState, GuidedTargets

DEFAULT_AVOIDANCE = params_path("avoidance.toml")
ACTIONS = ("report", "climb_descend", "horizontal", "perpendicular")
NONE, LOW, HIGH = 0, 1, 2
LANDING_STAGE = ("final", "rollout")
RECOVERY_S = 2.0               # AP_AVOIDANCE_STATE_RECOVERY_TIME_MS
MAX_AGE_S = 5.0                # MAX_OBSTACLE_AGE_MS
LOW_VELOCITY_MPS = 1.0         # slower intruders: fly directly away


@dataclass(frozen=True)
class AvoidanceParams:
    w_dist_xy: float = 1000.0     # m
    w_dist_z: float = 300.0
    w_time: float = 30.0          # s
    f_dist_xy: float = 300.0
    f_dist_z: float = 100.0
    f_time: float = 30.0
    f_action: str = "perpendicular"
    f_alt_min: float = 0.0        # m above the field; 0 = act at any height
    rtl_altitude: float = 100.0   # m above the field: descend to avoid only above it

    @staticmethod
    def load(path=DEFAULT_AVOIDANCE) -> "AvoidanceParams":
        cfg = load_toml(path)
        s = cfg.section("avd")
        p = AvoidanceParams(
            w_dist_xy=s.number("W_DIST_XY", 1000.0, min=0), w_dist_z=s.number("W_DIST_Z", 300.0, min=0),
            w_time=s.number("W_TIME", 30.0, min=1, max=120), f_dist_xy=s.number("F_DIST_XY", 300.0, min=0),
            f_dist_z=s.number("F_DIST_Z", 100.0, min=0), f_time=s.number("F_TIME", 30.0, min=1, max=120),
            f_action=s.string("F_ACTION", "perpendicular", choices=ACTIONS),
            f_alt_min=s.number("F_ALT_MIN", 0.0, min=0),
            rtl_altitude=s.number("RTL_ALTITUDE", 100.0, min=0))
        for sec in (s, cfg):
            sec.done()
        return p


def closest_horizontal(rel_p: np.ndarray, rel_v: np.ndarray, horizon: float) -> float:
    """Closest horizontal distance from the intruder over [0, horizon] (m);
    rel_p, rel_v: the intruder relative to us."""
    seg = rel_v[:2] * horizon
    ss = float(seg @ seg)
    s = 0.0 if ss < 1e-9 else min(max(-float(rel_p[:2] @ seg) / ss, 0.0), 1.0)
    return float(np.linalg.norm(rel_p[:2] + s * seg))


def closest_vertical(dz: float, dvz: float, horizon: float) -> float:
    """ArduPilot's vertical closest approach: now if the pair diverges
    vertically, else the vertical distance at the horizon's end."""
    if (dz >= 0 and dvz >= 0) or (dz <= 0 and dvz <= 0):
        return abs(dz)
    return abs(dz + dvz * horizon)


class ArduPlaneAvoidance:
    def __init__(self, params: AvoidanceParams, field_elevation: float,
                 events: list[tuple[float, str]] | None = None):
        self.p = params
        self.elev = field_elevation
        self.level = NONE
        self.changed_at = -math.inf
        self.events = [] if events is None else events     # told where the pilot's are
        self.hold_alt: float | None = None
        self.intruder = None                   # the most serious threat while HIGH

    def threat(self, own: AircraftState, others, wind_en) -> tuple[int, float, object | None]:
        """(level, time to closest approach, intruder) of the most serious threat."""
        best = (NONE, math.inf, None)
        mine = own.ground_velocity(wind_en)
        for o in others:
            if not o.airborne:
                continue
            rel_p = o.state.position - own.position
            rel_v = o.state.ground_velocity(wind_en) - mine
            level = NONE
            if closest_horizontal(rel_p, rel_v, self.p.f_time) < self.p.f_dist_xy:
                level = HIGH
            elif closest_horizontal(rel_p, rel_v, self.p.w_time) < self.p.w_dist_xy:
                level = LOW
            if level != NONE:
                if closest_vertical(rel_p[2], rel_v[2], self.p.w_time) > self.p.w_dist_z:
                    level = NONE
                elif closest_vertical(rel_p[2], rel_v[2], self.p.f_time) > self.p.f_dist_z:
                    level = LOW
            speed = float(np.hypot(*rel_v[:2]))
            now = float(np.hypot(*rel_p[:2]))
            tca = 0.0 if speed < 1e-6 else max(now - closest_horizontal(rel_p, rel_v, self.p.w_time), 0.0) / speed
            if level > best[0] or (level == best[0] and level != NONE and tca < best[1]):
                best = (level, tca, o)
        return best

    def update(self, t: float, own: AircraftState, others, wind_en, landing_stage: bool,
               pilot_targets: GuidedTargets | None) -> GuidedTargets | None:
        """The avoidance targets now, or None (the pilot flies)."""
        level, _, intruder = self.threat(own, others, wind_en)
        if level == HIGH:
            self.intruder = intruder
        elif self.intruder is not None:    # while HIGH is held, it keeps avoiding the one it saw
            self.intruder = next((o for o in others if o.id == self.intruder.id), self.intruder)
        intruder = self.intruder
        if level != self.level and (level > self.level or t - self.changed_at > RECOVERY_S):
            if self.level == HIGH and self.hold_alt is not None:
                self.events.append((t, "AVOID_ADSB: clear, resuming the pattern"))
            self.level, self.changed_at = level, t
        acting = (self.level == HIGH and intruder is not None and self.p.f_action != "report"
                  # ArduPlane takes no action in the landing stage, nor below F_ALT_MIN
                  and not landing_stage and own.alt - self.elev >= self.p.f_alt_min)
        if not acting:
            if self.level != HIGH:
                self.hold_alt = self.intruder = None    # recovered: the next HIGH enters the mode afresh
            return None
        base = pilot_targets or GuidedTargets(own.airspeed, 0.0, own.alt, own.heading, 0.0)
        if self.hold_alt is None:          # entering AVOID_ADSB: its waypoint is where we are
            self.hold_alt = own.alt
            self.events.append((t, f"AVOID_ADSB {intruder.id}: {self.p.f_action}"))
        # AVOID_ADSB is guided flight to a waypoint: where we entered it (a loiter, clockwise,
        # unless the action moves the waypoint away)
        heading, altitude = own.heading + math.radians(60), self.hold_alt
        if self.p.f_action in ("climb_descend", "perpendicular"):
            if own.alt > intruder.state.alt:           # 10 m above us, again and again: a full climb
                altitude = own.alt + 10.0
            elif own.alt - self.elev > self.p.rtl_altitude:
                altitude = own.alt - 10.0
        if self.p.f_action in ("horizontal", "perpendicular"):
            away = _perpendicular_away(own, intruder.state, wind_en)
            if away is not None:
                heading = away
        return GuidedTargets(base.airspeed, base.climb_rate, altitude, heading % (2 * math.pi), base.lateral_accel)


def _perpendicular_away(own: AircraftState, other: AircraftState, wind_en) -> float | None:
    """The heading along the part of our offset from the intruder that is
    perpendicular to its velocity (directly away from a slow intruder)."""
    d = (own.position - other.position)[:2]
    v = other.ground_velocity(wind_en)[:2]
    vv = float(v @ v)
    if math.sqrt(vv) >= LOW_VELOCITY_MPS:
        d = d - v * float(d @ v) / vv
    if float(np.hypot(*d)) < 1e-6:
        return None
    return math.atan2(d[0], d[1])


class AvoidingPilot:
    """A controller (sitl.world.Controller): the pattern pilot flies, and
    ArduPlane's avoidance takes over while it acts."""
    finished = False              # it flies until the world lets it go

    def __init__(self, pilot, params: AvoidanceParams):
        self.pilot = pilot
        self.id = pilot.id
        self.events = pilot.events        # one record of what the pilot and the avoidance did
        self.avoidance = ArduPlaneAvoidance(params, pilot.airport.field_elevation, self.events)

    def update(self, t: float, own: AircraftState, view) -> GuidedTargets | None:
        targets = self.pilot.update(t, own, view)
        scene = view.scene()
        override = self.avoidance.update(t, own, scene.others, scene.wind_en,
                                         self.pilot.leg in LANDING_STAGE, targets)
        return override or targets

    @property
    def leg(self) -> str:
        return self.pilot.leg

    @property
    def go_arounds(self) -> int:
        return self.pilot.go_arounds

    def go_around(self, t: float, own: AircraftState, why: str) -> None:
        self.pilot.go_around(t, own, why)
