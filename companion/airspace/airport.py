"""Airports, runways, the active runway from the wind, and traffic-pattern
reference paths built by FAA rules (AIM 4-3-3, AC 90-66C).

Nothing here knows any particular airport: runways, elevation, pattern
altitude and pattern sides come from params/airports/*.toml, and the
pattern geometry rules from params/pattern.toml.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .. import units
from ..config import ConfigError, Section, load_toml, params_path
from ..errors import CompanionError
from ..geo import LocalFrame, RunwayFrame, bearing, unit_vector
from .refpath import ReferencePath
from .route import Waypoint, fly_route
from ..types import AircraftState

DEFAULT_AIRPORT = params_path("airports", "kbtp.toml")
DEFAULT_PATTERN_RULES = params_path("pattern.toml")


class UnknownRunway(CompanionError, KeyError):
    """A runway the airport does not have (the message lists those it has)."""


class RunwayTooShort(CompanionError, ValueError):
    """No runway of the airport is long enough for the aircraft (the message says by how much)."""


# --------------------------------------------------------------------------
# rules
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class LandingGate:
    """An arrival succeeds when its track crosses the landing threshold
    aligned with the runway, near the centreline and low enough to land."""

    max_heading_error: float   # rad
    max_lateral: float         # m from the centreline
    max_height_agl: float      # m


@dataclass(frozen=True)
class PatternRules:
    downwind_offset: float      # m abeam the runway
    entry_leg: float            # m, length of the 45-degree entry leg
    entry_angle: float          # rad between the entry leg and the downwind
    base_angle: float           # rad: turn base when the threshold is this far behind
    min_final: float            # m, shortest final after the turn from base
    crossover_height: float     # m above pattern altitude when crossing midfield
    pattern_clearance: float    # m kept from the pattern when routing to the entry
    threshold_crossing_height: float   # m AGL over the threshold
    rollout: float              # m of runway the path continues over after the threshold
    enroute_speed: float        # m/s
    pattern_speed: float        # m/s
    final_speed: float          # m/s
    max_bank: float             # rad, bank the path is flown with
    max_climb_rate: float       # m/s
    intercept_distance: float   # m: cross-track error that gives a 45-degree intercept
    straight_in_distance: float # m: established on final within this -> straight in
    straight_in_heading: float  # rad: ... and aligned within this
    straight_in_offset: float   # rad: ... and inside this angle off the centreline
    gate: LandingGate
    altitude_offset: float = 0.0   # m a pilot flies the pattern above the published altitude
    base_extension: float = 0.0    # m the downwind is extended before turning base

    @staticmethod
    def load(path: str | Path = DEFAULT_PATTERN_RULES) -> "PatternRules":
        cfg = load_toml(path)
        p = cfg.section("pattern")
        g = cfg.section("landing_gate")
        rules = PatternRules(
            downwind_offset=units.nm_to_m(p.number("downwind_offset_nm", required=True, min=0.2, max=2.0)),
            entry_leg=units.nm_to_m(p.number("entry_leg_nm", required=True, min=0.2)),
            entry_angle=math.radians(p.number("entry_angle_deg", 45.0, min=10, max=90)),
            base_angle=math.radians(p.number("base_turn_angle_deg", 45.0, min=10, max=80)),
            min_final=units.nm_to_m(p.number("min_final_nm", 0.25, min=0.0)),
            crossover_height=units.ft_to_m(p.number("crossover_height_ft", 500.0, min=0)),
            pattern_clearance=units.nm_to_m(p.number("pattern_clearance_nm", 0.8, min=0.1)),
            threshold_crossing_height=units.ft_to_m(p.number("threshold_crossing_height_ft", 50.0, min=0)),
            rollout=p.number("rollout_m", 300.0, min=0),
            enroute_speed=units.kt_to_mps(p.number("enroute_speed_kt", required=True, min=30)),
            pattern_speed=units.kt_to_mps(p.number("pattern_speed_kt", required=True, min=30)),
            final_speed=units.kt_to_mps(p.number("final_speed_kt", required=True, min=30)),
            max_bank=math.radians(p.number("max_bank_deg", 25.0, min=5, max=45)),
            max_climb_rate=units.fpm_to_mps(p.number("max_climb_rate_fpm", 1000.0, min=100)),
            intercept_distance=p.number("intercept_distance_m", 500.0, min=50),
            straight_in_distance=units.nm_to_m(p.number("straight_in_max_nm", 3.0, min=0)),
            straight_in_heading=math.radians(p.number("straight_in_max_heading_error_deg", 30.0, min=0, max=90)),
            straight_in_offset=math.radians(p.number("straight_in_max_offset_deg", 10.0, min=0, max=45)),
            gate=LandingGate(
                max_heading_error=math.radians(g.number("max_heading_error_deg", required=True, min=1, max=90)),
                max_lateral=g.number("max_lateral_m", required=True, min=10),
                max_height_agl=units.ft_to_m(g.number("max_height_ft_agl", required=True, min=50)),
            ),
        )
        for s in (p, g, cfg):
            s.done()
        return rules


# --------------------------------------------------------------------------
# airport and runways
# --------------------------------------------------------------------------
FINAL_MIN_M = 200.0      # the final approach funnel (Runway.in_final_funnel): from this far ...
FINAL_MAX_M = 3000.0     # ... to this far before the threshold,
FINAL_LATERAL_M = 150.0  # this near the centreline, or farther out within a funnel
FINAL_FUNNEL = 1.0 / 6.0  # of 1:6 (9.5 deg): the AUTO landing captured 200-400 m offsets from
                          # 1-2.5 km in every wind of `sitl landings` (a wider window than 150 m)
FINAL_HEADING = math.radians(25)   # and headed within this of the runway
# already in the pattern (Airport.pattern_leg): on the downwind or base leg within this of it, ...
JOINED_LATERAL_M = 700.0
JOINED_HEADING = math.radians(40)  # ... headed along it within this, ...
JOINED_HEIGHT_M = units.ft_to_m(400)   # ... within this of pattern altitude (on base: not above it by more,
JOINED_BASE_MIN_FRACTION = 0.5     # nor lower than this share of it: lower, a new pattern is a go-around)
# a circuit begun past the usual crosswind turn (a long climb-out) turns crosswind this far ahead
CROSSWIND_AHEAD_M = 300.0


@dataclass(frozen=True)
class Runway:
    """One landing direction: its threshold, heading and traffic side."""

    ident: str
    threshold: np.ndarray     # (2,) east, north (m)
    heading: float            # rad, landing direction (toward the far threshold)
    length: float             # m, threshold to far threshold
    pattern_side: int         # +1 left traffic, -1 right traffic
    width: float = 30.0       # m

    # computed once (a frozen runway's are fixed): every gate check converts frames with them
    @cached_property
    def along(self) -> np.ndarray:
        out = unit_vector(self.heading)
        out.setflags(write=False)
        return out

    @cached_property
    def toward_pattern(self) -> np.ndarray:
        """Unit vector from the centreline toward the downwind side."""
        a = self.along
        out = np.array([-a[1], a[0]]) * self.pattern_side
        out.setflags(write=False)
        return out

    def to_runway(self, east, north):
        """Local (east, north) -> (u along the landing direction from the
        threshold, v toward the pattern side), metres."""
        de = np.asarray(east, dtype=float) - self.threshold[0]
        dn = np.asarray(north, dtype=float) - self.threshold[1]
        a, p = self.along, self.toward_pattern
        return de * a[0] + dn * a[1], de * p[0] + dn * p[1]

    def from_runway(self, u, v):
        a, p = self.along, self.toward_pattern
        u = np.asarray(u, dtype=float)
        v = np.asarray(v, dtype=float)
        return (self.threshold[0] + u * a[0] + v * p[0],
                self.threshold[1] + u * a[1] + v * p[1])

    def headwind(self, wind_en) -> float:
        """Headwind (m/s) for a landing on this runway; wind_en is the air's
        velocity (toward), so a headwind blows against `along`."""
        return -float(np.dot(np.asarray(wind_en, dtype=float), self.along))

    def in_final_funnel(self, east, north, heading=None):
        """On the final approach: FINAL_MIN_M-FINAL_MAX_M before the threshold,
        within FINAL_LATERAL_M of the extended centreline or, farther out, a
        1:6 funnel, and (given a heading, rad) within FINAL_HEADING of the
        runway's. Where an aircraft may hand over to the AUTO landing, and the
        only place an arrival may be below the stabilised-approach gate."""
        u, v = self.to_runway(east, north)
        lateral = np.maximum(FINAL_LATERAL_M, -u * FINAL_FUNNEL)
        inside = (-FINAL_MAX_M < u) & (u < -FINAL_MIN_M) & (np.abs(v) < lateral)
        if heading is not None:
            err = np.abs(units.wrap_pi(np.asarray(heading) - self.heading))
            inside = inside & (err < FINAL_HEADING)
        return inside

    def holds(self, east, north, lateral: float, margin: float = 50.0) -> bool:
        """A point on this runway (or `margin` short of or past it), within
        `lateral` of the centreline: where an aircraft on the ground occupies it."""
        u, v = self.to_runway(east, north)
        return bool(-margin <= u <= self.length + margin and abs(v) <= lateral)

    def gate_crossing(self, positions: np.ndarray, gate: LandingGate,
                      field_elevation: float) -> np.ndarray:
        """For tracks (..., T+1, 3) return, per track, the index j (1..T) of the
        sample at the end of the interval in which it crosses the landing gate,
        or 0 if it never does."""
        u, v = self.to_runway(positions[..., 0], positions[..., 1])
        u0, u1 = u[..., :-1], u[..., 1:]
        crosses = (u0 < 0.0) & (u1 >= 0.0)
        if not crosses.any():             # the common case, far from this threshold
            return np.zeros(positions.shape[:-2], dtype=int)
        frac = np.where(crosses, -u0 / np.where(crosses, u1 - u0, 1.0), 0.0)
        v_at = v[..., :-1] + frac * (v[..., 1:] - v[..., :-1])
        z = positions[..., 2]
        h_at = z[..., :-1] + frac * (z[..., 1:] - z[..., :-1]) - field_elevation
        de = positions[..., 1:, 0] - positions[..., :-1, 0]
        dn = positions[..., 1:, 1] - positions[..., :-1, 1]
        track_err = np.abs(np.angle(np.exp(1j * (np.arctan2(de, dn) - self.heading))))
        ok = (crosses & (np.abs(v_at) <= gate.max_lateral) & (h_at <= gate.max_height_agl)
              & (h_at >= 0.0) & (track_err <= gate.max_heading_error))
        first = np.argmax(ok, axis=-1) + 1
        return np.where(np.any(ok, axis=-1), first, 0)


@dataclass(frozen=True)
class Airport:
    icao: str
    name: str
    frame: LocalFrame
    field_elevation: float         # m MSL
    pattern_altitude: float        # m MSL
    runways: tuple[Runway, ...]
    calm_wind_runway: str
    calm_wind_speed: float         # m/s; below it the calm-wind runway is used
    trajair_frame: RunwayFrame
    source: str                    # file it came from

    def runway(self, ident: str) -> Runway:
        for r in self.runways:
            if r.ident == ident:
                return r
        raise UnknownRunway(f"{self.icao} has no runway {ident!r} "
                       f"(runways: {', '.join(r.ident for r in self.runways)})")

    def runway_index(self, ident: str) -> int:
        return [r.ident for r in self.runways].index(self.runway(ident).ident)

    def active_runway(self, wind_en, min_length: float = 0.0) -> Runway:
        """The runway with the greatest headwind; in calm wind the airport's
        calm-wind runway. Only runways of at least `min_length` m (what the
        aircraft's landing needs here) are chosen from."""
        wind_en = np.asarray(wind_en, dtype=float)
        if not np.all(np.isfinite(wind_en)):
            raise ValueError(f"wind must be finite, got {wind_en!r}")
        usable = self.usable_runways(min_length)
        calm = self.runway(self.calm_wind_runway)
        if float(np.hypot(*wind_en)) < self.calm_wind_speed and calm in usable:
            return calm
        return max(usable, key=lambda r: r.headwind(wind_en))

    def usable_runways(self, min_length: float = 0.0) -> list[Runway]:
        """The runways of at least `min_length` m; refused, saying so, if there are none."""
        usable = [r for r in self.runways if r.length >= min_length]
        if not usable:
            longest = max(self.runways, key=lambda r: r.length)
            raise RunwayTooShort(f"{self.icao}: no runway is long enough to land on: the aircraft needs "
                                 f"{min_length:.0f} m here ({units.m_to_ft(min_length):,.0f} ft at "
                                 f"{units.m_to_ft(self.field_elevation):,.0f} ft), the longest, {longest.ident}, "
                                 f"has {longest.length:.0f} m between its thresholds")
        return usable

    # -- reference paths ------------------------------------------------------
    def pattern_route(self, runway: Runway, start: np.ndarray, rules: PatternRules,
                      heading: float | None = None, entry: str = "45",
                      alt: float | None = None) -> list["Waypoint"]:
        """Waypoints from `start` (east, north) to land on `runway`, by the AIM.

        entry "45" (the default): a 45-degree entry to midfield downwind.
        Arrivals from the non-pattern side cross midfield above pattern
        altitude and turn back outside the pattern (teardrop) to join the 45;
        arrivals from either end step around the pattern to the outside.
        entry "straight_in": to a final approach point on the extended
        centreline, then final. An aircraft already established on final
        (aligned, near the centreline, within the straight-in distance)
        continues straight in whatever the entry. With its altitude `alt`
        known, one already flying the downwind or the base leg (`pattern_leg`)
        flies the pattern on from there."""
        g = self._geometry(runway, rules)
        su, sv = runway.to_runway(start[0], start[1])
        wps: list[Waypoint] = []
        add = self._adder(runway, wps)
        aligned = heading is not None and \
            abs(units.wrap_pi(heading - runway.heading)) <= rules.straight_in_heading
        if aligned and 0 < -su <= rules.straight_in_distance and \
                abs(sv) <= max(rules.gate.max_lateral, -su * math.tan(rules.straight_in_offset)):
            return self._final_legs(runway, rules, wps)
        joined = (self.pattern_leg(runway, start[0], start[1], alt, heading, rules)
                  if entry == "45" and heading is not None and alt is not None else None)
        if joined == "downwind":
            return self._downwind_to_landing(runway, rules, wps, from_u=su)
        if joined == "base":
            return self._base_to_landing(runway, rules, wps, su)
        if entry == "straight_in":
            faf = -rules.straight_in_distance
            if su > faf + 500.0:       # not yet behind the approach end: go round to it
                side = g["v_max"] if sv >= 0 else g["v_min"]
                if su > g["u_min"]:
                    add(g["u_max"] if su > g["u_max"] else su, side, g["tpa"], "arrival", rules.enroute_speed)
                add(faf, side, g["tpa"], "arrival", rules.enroute_speed)
            glide = g["tch"] + rules.straight_in_distance * math.tan(math.radians(3.0))
            add(faf, 0.0, min(glide, g["tpa"]), "arrival", rules.enroute_speed)
            return self._final_legs(runway, rules, wps)
        if entry != "45":
            raise ValueError(f"unknown pattern entry {entry!r}: use '45' or 'straight_in'")
        m = rules.pattern_clearance
        if sv >= g["v_max"]:
            pass                                                # already outside the downwind
        elif su < g["u_min"] or su > g["u_max"]:
            # behind the approach end or beyond the departure end: step around
            # the pattern to the outside, clear of base, final and upwind
            add(g["u_min"] if su < g["u_min"] else g["u_max"], g["entry_start"][1], g["tpa"],
                "arrival", rules.enroute_speed)
        else:
            # abeam the field on the wrong side (or over it): cross midfield
            # above pattern altitude, then teardrop onto the 45
            if sv < g["v_min"]:
                add(runway.length / 2.0, g["v_min"], g["cross_alt"], "crossover", rules.enroute_speed)
            add(runway.length / 2.0, g["entry_start"][1] + m / 2.0, g["cross_alt"], "crossover",
                rules.pattern_speed)
        add(g["entry_start"][0], g["entry_start"][1], g["tpa"], "arrival", rules.enroute_speed)
        add(g["join"][0], g["join"][1], g["tpa"], "entry45", rules.pattern_speed)
        return self._downwind_to_landing(runway, rules, wps)

    def circuit_route(self, runway: Runway, rules: PatternRules,
                      from_u: float | None = None) -> list["Waypoint"]:
        """After a go-around (or a touch-and-go): climb out over the runway,
        crosswind at the departure end, downwind, base, final. `from_u`:
        where along the runway the aircraft is now; one already past the
        usual crosswind turn turns crosswind just ahead of where it is."""
        g = self._geometry(runway, rules)
        wps: list[Waypoint] = []
        add = self._adder(runway, wps)
        climb_out = runway.length + g["d"] * 0.6
        if from_u is not None:
            climb_out = max(climb_out, from_u + CROSSWIND_AHEAD_M)
        add(climb_out, 0.0, g["tpa"] - units.ft_to_m(300), "upwind", rules.pattern_speed)
        add(climb_out, g["d"], g["tpa"], "crosswind", rules.pattern_speed)
        return self._downwind_to_landing(runway, rules, wps)

    def departure_route(self, runway: Runway, rules: PatternRules, exit_bearing: float,
                        exit_distance: float) -> list["Waypoint"]:
        """Take off from `runway`: climb straight out to within 300 ft of
        pattern altitude beyond the departure end (AIM 4-3-3), then turn onto
        the exit bearing and leave, climbing to pattern altitude + 500 ft."""
        g = self._geometry(runway, rules)
        wps: list[Waypoint] = []
        add = self._adder(runway, wps)
        add(runway.length + g["d"] * 0.6, 0.0, g["tpa"] - units.ft_to_m(300), "upwind",
            rules.pattern_speed)
        e = exit_distance * math.sin(exit_bearing)
        n = exit_distance * math.cos(exit_bearing)
        wps.append(Waypoint(float(e), float(n), g["tpa"] + units.ft_to_m(500), "departure",
                            rules.enroute_speed))
        return wps

    # -- route pieces -------------------------------------------------------------
    def _geometry(self, runway: Runway, rules: PatternRules) -> dict:
        d = rules.downwind_offset
        tpa = self.pattern_altitude + rules.altitude_offset
        u_base = -max(d / math.tan(rules.base_angle), rules.min_final) - rules.base_extension
        ce, se = math.cos(rules.entry_angle), math.sin(rules.entry_angle)
        join = np.array([runway.length / 2.0, d])                # midfield on the downwind
        m = rules.pattern_clearance
        return {"d": d, "tpa": tpa, "u_base": u_base, "join": join,
                "entry_start": join + rules.entry_leg * np.array([ce, se]),
                "u_min": u_base - m, "u_max": runway.length + m, "v_min": -m, "v_max": d + m,
                "cross_alt": tpa + rules.crossover_height,
                "tch": self.field_elevation + rules.threshold_crossing_height}

    @staticmethod
    def _adder(runway: Runway, wps: list):
        def add(u, v, alt, leg, speed):
            e, n = runway.from_runway(u, v)
            wps.append(Waypoint(float(e), float(n), float(alt), leg, speed))
        return add

    def pattern_leg(self, runway: Runway, east: float, north: float, alt: float, heading: float,
                    rules: PatternRules) -> str | None:
        """"downwind" or "base" for an aircraft flying that leg of `runway`'s
        pattern (near it, headed along it, at its height), else None."""
        g = self._geometry(runway, rules)
        u, v = runway.to_runway(east, north)
        along = math.sin(heading) * runway.along[0] + math.cos(heading) * runway.along[1]
        across = math.sin(heading) * runway.toward_pattern[0] + math.cos(heading) * runway.toward_pattern[1]
        lined_up = math.cos(JOINED_HEADING)
        height = alt - self.field_elevation
        if (abs(v - g["d"]) < JOINED_LATERAL_M and g["u_base"] - JOINED_LATERAL_M < u < runway.length
                and along < -lined_up and abs(alt - g["tpa"]) < JOINED_HEIGHT_M):
            return "downwind"
        if (g["u_base"] - JOINED_LATERAL_M < u < 0 and 0 < v < g["d"] + JOINED_LATERAL_M and across < -lined_up
                and JOINED_BASE_MIN_FRACTION * (g["tpa"] - self.field_elevation) < height
                < g["tpa"] - self.field_elevation + JOINED_HEIGHT_M):
            return "base"
        return None

    def _downwind_to_landing(self, runway: Runway, rules: PatternRules, wps: list,
                             from_u: float | None = None) -> list:
        """Downwind at pattern altitude to abeam the threshold, then descend
        through base and final to the threshold crossing height. `from_u`:
        flown from there on the downwind (past abeam the threshold, or past
        the usual base turn: base now), not from the 45 entry's join."""
        g = self._geometry(runway, rules)
        add = self._adder(runway, wps)
        d, tpa, tch, u_base = g["d"], g["tpa"], g["tch"], g["u_base"]
        if from_u is None or from_u > 0.0:
            add(0.0, d, tpa, "downwind", rules.pattern_speed)
        base_run = abs(u_base)
        total = base_run + d + base_run

        def alt_at(s):
            return tpa + (tch - tpa) * s / total
        turn_base = u_base if from_u is None or from_u > u_base else from_u
        if turn_base == u_base:
            add(u_base, d, alt_at(base_run), "downwind", rules.pattern_speed)
        add(turn_base, 0.0, alt_at(base_run + d), "base", rules.final_speed)
        return self._final_legs(runway, rules, wps)

    def _base_to_landing(self, runway: Runway, rules: PatternRules, wps: list, u: float) -> list:
        """On the base leg at `u` along the runway: base on to the centreline, then final."""
        g = self._geometry(runway, rules)
        base_run = abs(g["u_base"])
        alt = g["tpa"] + (g["tch"] - g["tpa"]) * (base_run + g["d"]) / (2 * base_run + g["d"])
        self._adder(runway, wps)(u, 0.0, alt, "base", rules.final_speed)
        return self._final_legs(runway, rules, wps)

    def _final_legs(self, runway: Runway, rules: PatternRules, wps: list) -> list:
        add = self._adder(runway, wps)
        add(0.0, 0.0, self.field_elevation + rules.threshold_crossing_height, "final", rules.final_speed)
        add(min(rules.rollout, runway.length), 0.0, self.field_elevation, "rollout", rules.final_speed)
        return wps

    def pattern_path(self, runway: Runway | str, start: AircraftState,
                     rules: PatternRules, dt: float = 1.0) -> ReferencePath:
        """The path a competent pilot flies from `start` around the pattern to
        the threshold in empty sky: the route's legs, flown with the
        coordinated-turn model at the rules' bank and speeds."""
        if isinstance(runway, str):
            runway = self.runway(runway)
        route = self.pattern_route(runway, np.array([start.east, start.north]), rules, start.heading,
                                   alt=start.alt)
        return _flown(route, start, rules, runway, dt)

    def circuit_path(self, runway: Runway, start: AircraftState, rules: PatternRules,
                     dt: float = 1.0) -> ReferencePath:
        """The circuit (`circuit_route`) from `start`, flown as `pattern_path`
        flies its route: what follows a go-around's climb-out."""
        u, _ = runway.to_runway(start.east, start.north)
        return _flown(self.circuit_route(runway, rules, from_u=float(u)), start, rules, runway, dt)


def _flown(route: list[Waypoint], start: AircraftState, rules: PatternRules, runway: Runway,
           dt: float) -> ReferencePath:
    """A route flown from `start` with the coordinated-turn model at the rules' bank and climb."""
    return fly_route(route, start, rules.max_bank, rules.max_climb_rate, rules.intercept_distance,
                     runway.ident, dt)


# --------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------
HEADING_TOLERANCE_DEG = 3.0     # a runway's stated true heading against its thresholds' bearing


def load_airport(path: str | Path = DEFAULT_AIRPORT) -> Airport:
    cfg = load_toml(path)
    icao = cfg.string("icao", required=True)
    name = cfg.string("name", icao)
    elev = units.ft_to_m(cfg.number("field_elevation_ft", required=True, min=-1500, max=15000))
    tpa = elev + units.ft_to_m(cfg.number("pattern_altitude_ft_agl", required=True, min=300, max=3000))
    calm = cfg.string("calm_wind_runway", required=True)
    calm_speed = units.kt_to_mps(cfg.number("calm_wind_kt", 3.0, min=0.0))

    raw: list[tuple[Section, str, float, float, str, str, float, float | None]] = []
    for rs in cfg.sections("runways"):
        ident = rs.string("ident", required=True)
        lat = rs.number("threshold_lat_deg", required=True, min=-90, max=90)
        lon = rs.number("threshold_lon_deg", required=True, min=-180, max=180)
        opposite = rs.string("opposite", required=True)
        side = rs.string("pattern", "left", choices=("left", "right"))
        width = units.ft_to_m(rs.number("width_ft", 100, min=20, max=500))
        # as the data gave them (an imported file): checked, or kept for the reader
        heading = rs.number("heading_deg_true", min=0, max=360) if rs.has("heading_deg_true") else None
        if rs.has("threshold_elevation_ft"):
            rs.number("threshold_elevation_ft", min=-1500, max=15000)
        if rs.has("displaced_threshold_ft"):
            rs.number("displaced_threshold_ft", min=0)
        rs.string("surface", "")
        raw.append((rs, ident, lat, lon, opposite, side, width, heading))
        rs.done()
    idents = [r[1] for r in raw]
    if len(set(idents)) != len(idents):
        raise ConfigError(f"{path}: key 'runways': duplicate runway idents {idents}")
    by_ident = {r[1]: r for r in raw}

    if cfg.has("reference_lat_deg") or cfg.has("reference_lon_deg"):
        ref_lat = cfg.number("reference_lat_deg", required=True, min=-90, max=90)
        ref_lon = cfg.number("reference_lon_deg", required=True, min=-180, max=180)
    else:   # default: the centroid of the thresholds
        ref_lat = float(np.mean([r[2] for r in raw]))
        ref_lon = float(np.mean([r[3] for r in raw]))
    frame = LocalFrame(ref_lat, ref_lon, elev)

    runways = []
    for rs, ident, lat, lon, opposite, side, width, heading in raw:
        if opposite not in by_ident or opposite == ident:
            raise rs.error("opposite", f"must name another runway of this file, got {opposite!r}")
        e0, n0, _ = frame.to_local(lat, lon, elev)
        e1, n1, _ = frame.to_local(by_ident[opposite][2], by_ident[opposite][3], elev)
        length = math.hypot(e1 - e0, n1 - n0)
        if length < 100.0:
            raise rs.error("threshold_lat_deg", f"runway {ident} is only {length:.0f} m long")
        drawn = math.degrees(bearing(e0, n0, e1, n1)) % 360.0
        if heading is not None and abs((heading - drawn + 180.0) % 360.0 - 180.0) > HEADING_TOLERANCE_DEG:
            raise rs.error("heading_deg_true", f"is {heading:g} but the thresholds lie {drawn:.1f} deg apart: "
                                               "one of them is wrong")
        runways.append(Runway(ident, np.array([float(e0), float(n0)]),
                              float(bearing(e0, n0, e1, n1)), length,
                              +1 if side == "left" else -1, width))
    if calm not in by_ident:
        raise cfg.error("calm_wind_runway", f"must be one of {idents}, got {calm!r}")

    tj = cfg.section("trajair", required=False)
    origin = tj.string("origin_runway", runways[0].ident)
    if origin not in by_ident:
        raise tj.error("origin_runway", f"must be one of {idents}, got {origin!r}")
    o = next(r for r in runways if r.ident == origin)
    trajair = RunwayFrame(float(o.threshold[0]), float(o.threshold[1]), o.heading)
    tj.done()
    cfg.done()
    return Airport(icao, name, frame, elev, tpa, tuple(runways), calm, calm_speed,
                   trajair, str(path))
