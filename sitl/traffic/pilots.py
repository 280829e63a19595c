"""Rule-based pattern pilots: competent VFR pilots at a non-towered field.

A pilot picks the runway the wind favours, flies the AIM pattern route for
its entry (45-degree entry, or straight-in when told), and sequences with
the traffic it sees:
  * spacing: it keeps a time gap to the aircraft ahead of it in the landing
    order; short of it, it makes a 360 before joining (arrival legs) or
    extends its downwind, and goes around from base or final;
  * runway: it goes around when the runway is occupied as it nears the
    threshold, or when separation on final is lost;
  * right of way (14 CFR 91.113): head-on, both turn right; converging, the
    aircraft on the right has the right of way; an aircraft on final (the
    lower one) has it over one in the pattern; overtaking passes on the
    right;
  * see and avoid, the last layer, every second: traffic about to pass
    within 300 m at a similar height -> turn right, the higher aircraft
    climbing and the lower descending, until clear.
At most two 360s per arrival: more starved aircraft that kept seeing new
traffic land ahead of them.
Each pilot's speeds, pattern width, bank, turn points, spacing and reaction
time come from a seeded generator (`PilotStyle.draw`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from companion import units
from companion.airspace.airport import Airport, PatternRules, Runway
from companion.config import load_toml, params_path
from companion.airspace.route import RouteFollower
from companion.rules.separation import time_to_closest_approach
from companion.types import AircraftState, GuidedTargets

DEFAULT_PILOTS = params_path("pilots.toml")
FINAL_LEGS = ("base", "final", "rollout")
ARRIVAL_LEGS = ("arrival", "crossover", "entry45")


@dataclass(frozen=True)
class PilotConfig:
    """Ranges the pilots' styles are drawn from, and the shared rules."""
    downwind_offset_nm: tuple[float, float]
    pattern_speed_kt: tuple[float, float]
    final_speed_kt: tuple[float, float]
    enroute_speed_kt: tuple[float, float]
    bank_deg: tuple[float, float]
    altitude_offset_ft: tuple[float, float]
    base_turn_angle_deg: tuple[float, float]
    spacing_s: tuple[float, float]
    reaction_s: tuple[float, float]
    max_extension_nm: float
    max_orbits: int
    go_around_gap_s: float
    final_separation_m: float
    runway_occupancy_s: float
    conflict_distance_m: float
    conflict_vertical_ft: float
    conflict_horizon_s: float
    give_way_turn_deg: float
    give_way_s: float
    avoid_distance_m: float
    avoid_horizon_s: float
    avoid_vertical_ft: float
    avoid_turn_deg: float
    avoid_s: float
    # a field's own habit, optional (the pattern rules' values when absent): how far out the
    # entry leg starts and the angle it joins the downwind at
    entry_leg_nm: tuple[float, float] | None = None
    entry_angle_deg: tuple[float, float] | None = None

    @staticmethod
    def load(path=DEFAULT_PILOTS) -> "PilotConfig":
        cfg = load_toml(path)
        st, sq = cfg.section("style"), cfg.section("sequencing")
        r = lambda k: st.range(k, required=True)   # noqa: E731
        c = PilotConfig(
            downwind_offset_nm=r("downwind_offset_nm"), pattern_speed_kt=r("pattern_speed_kt"),
            final_speed_kt=r("final_speed_kt"), enroute_speed_kt=r("enroute_speed_kt"),
            bank_deg=r("bank_deg"), altitude_offset_ft=r("altitude_offset_ft"),
            base_turn_angle_deg=r("base_turn_angle_deg"), spacing_s=r("spacing_s"),
            reaction_s=r("reaction_s"),
            max_extension_nm=sq.number("max_extension_nm", required=True, min=0),
            max_orbits=sq.integer("max_orbits", required=True, min=0),
            go_around_gap_s=sq.number("go_around_gap_s", required=True, min=0),
            final_separation_m=sq.number("final_separation_m", required=True, min=0),
            runway_occupancy_s=sq.number("runway_occupancy_s", required=True, min=0),
            conflict_distance_m=sq.number("conflict_distance_m", required=True, min=0),
            conflict_vertical_ft=sq.number("conflict_vertical_ft", required=True, min=0),
            conflict_horizon_s=sq.number("conflict_horizon_s", required=True, min=1),
            give_way_turn_deg=sq.number("give_way_turn_deg", required=True, min=0, max=180),
            give_way_s=sq.number("give_way_s", required=True, min=1),
            avoid_distance_m=sq.number("avoid_distance_m", required=True, min=0),
            avoid_horizon_s=sq.number("avoid_horizon_s", required=True, min=1),
            avoid_vertical_ft=sq.number("avoid_vertical_ft", required=True, min=0),
            avoid_turn_deg=sq.number("avoid_turn_deg", required=True, min=0, max=180),
            avoid_s=sq.number("avoid_s", required=True, min=1),
            entry_leg_nm=st.range("entry_leg_nm", min=0.2) if st.has("entry_leg_nm") else None,
            entry_angle_deg=st.range("entry_angle_deg", min=10, max=90) if st.has("entry_angle_deg") else None,
        )
        for s in (st, sq, cfg):
            s.done()
        return c


@dataclass(frozen=True)
class PilotStyle:
    rules: PatternRules       # the pattern rules as this pilot flies them
    spacing_s: float          # time gap kept to the aircraft ahead at the threshold
    reaction_s: float         # how often the pilot reassesses the traffic

    def with_base_extension(self, metres: float) -> "PilotStyle":
        """The style flown in an aircraft type that needs a longer final (the
        c172p descends at ~500 ft/min where the tight pattern asks 1000)."""
        return replace(self, rules=replace(self.rules, base_extension=metres))

    @staticmethod
    def draw(rng: np.random.Generator, base: PatternRules, cfg: PilotConfig) -> "PilotStyle":
        u = lambda lo_hi: float(rng.uniform(*lo_hi))   # noqa: E731
        rules = replace(
            base,
            downwind_offset=units.nm_to_m(u(cfg.downwind_offset_nm)),
            pattern_speed=units.kt_to_mps(u(cfg.pattern_speed_kt)),
            final_speed=units.kt_to_mps(u(cfg.final_speed_kt)),
            enroute_speed=units.kt_to_mps(u(cfg.enroute_speed_kt)),
            max_bank=math.radians(u(cfg.bank_deg)),
            altitude_offset=units.ft_to_m(u(cfg.altitude_offset_ft)),
            base_angle=math.radians(u(cfg.base_turn_angle_deg)),
        )
        style = PilotStyle(rules, u(cfg.spacing_s), u(cfg.reaction_s))
        # drawn after the rest, so that a file without a habit draws the same pilots as before
        if cfg.entry_leg_nm is not None:
            style = replace(style, rules=replace(style.rules, entry_leg=units.nm_to_m(u(cfg.entry_leg_nm))))
        if cfg.entry_angle_deg is not None:
            style = replace(style, rules=replace(style.rules, entry_angle=math.radians(u(cfg.entry_angle_deg))))
        return style


@dataclass
class Traffic:
    """Another aircraft as a pilot sees it (position, velocity, on the runway?)."""
    id: str
    state: AircraftState
    on_runway: bool


class PatternPilot:
    """A controller (see sitl.world.Controller) that flies the pattern."""
    finished = False              # it flies until the world lets it go (a wrapper may end it)

    def __init__(self, ident: str, airport: Airport, style: PilotStyle, cfg: PilotConfig,
                 start: AircraftState, runway: Runway, intent: str = "arrival",
                 entry: str = "45", exit_bearing: float | None = None,
                 exit_distance: float = 12000.0):
        if intent not in ("arrival", "departure"):
            raise ValueError(f"pilot intent must be 'arrival' or 'departure', got {intent!r}")
        self.id = ident
        self.airport = airport
        self.style = style
        self.cfg = cfg
        self.runway = runway
        self.intent = intent
        self.entry = entry
        self.extension = 0.0
        self.go_arounds = 0
        self.orbiting = False
        self.orbits = 0                # 360s flown for spacing on this arrival
        self.orbit_turned = 0.0
        self.give_way_until = -math.inf
        self.give_way_heading = 0.0
        self.avoid_until = -math.inf
        self.avoid_heading = 0.0
        self.avoid_altitude = 0.0
        self.next_assessment = 0.0
        self.last_update: float | None = None
        self.events: list[tuple[float, str]] = []
        if intent == "arrival":
            route = airport.pattern_route(runway, np.array([start.east, start.north]),
                                          style.rules, start.heading, entry)
        else:
            if exit_bearing is None:
                raise ValueError("a departure needs an exit bearing")
            route = airport.departure_route(runway, style.rules, exit_bearing, exit_distance)
        self._follow(route, start)

    # -- controller ---------------------------------------------------------------
    def update(self, t: float, own: AircraftState, view) -> GuidedTargets | None:
        dt = 0.0 if self.last_update is None else t - self.last_update
        self.last_update = t
        if t >= self.next_assessment:
            self._assess(t, own, view)
            self.next_assessment = t + self.style.reaction_s
        r = self.style.rules
        cmd = self.follower.command(own.east, own.north, own.alt, own.heading)
        if cmd is None:        # route flown (a departure gone, or past the runway end)
            return GuidedTargets(own.airspeed, 0.0, own.alt, own.heading, 0.0)
        lat = units.G * math.tan(r.max_bank)
        heading = cmd.heading
        if self.orbiting:                                   # a 360 to the traffic side
            self.orbit_turned += abs(own.turn_rate) * dt
            heading = own.heading - self.runway.pattern_side * math.radians(90)
            if self.orbit_turned >= 2 * math.pi - math.radians(20):
                self._event(t, "360 done")
                self.orbiting = False
        if t < self.give_way_until:
            heading = self.give_way_heading
        altitude = cmd.altitude
        self._see_and_avoid(t, own, view)
        if t < self.avoid_until:
            heading, altitude = self.avoid_heading, self.avoid_altitude
        return GuidedTargets(cmd.speed, r.max_climb_rate, altitude, heading % (2 * math.pi), lat)

    @property
    def leg(self) -> str:
        return self.follower.leg

    def _see_and_avoid(self, t: float, own: AircraftState, view) -> None:
        """The last layer, every second: traffic about to pass too close at a
        similar height -> turn right and climb (if we are the higher one, or
        level and later in the alphabet) or descend, until clear."""
        if t < self.avoid_until - self.cfg.avoid_s + 5.0:
            return                                 # keep a fresh manoeuvre a few seconds
        mine = own.ground_velocity()
        for o in view.scene().others:
            if not o.airborne:
                continue
            dz = own.alt - o.state.alt
            if abs(dz) > units.ft_to_m(self.cfg.avoid_vertical_ft):
                continue
            tcpa, dcpa = time_to_closest_approach(own.position, mine, o.state.position,
                                                  o.state.ground_velocity())
            now = math.hypot(o.state.east - own.east, o.state.north - own.north)
            if min(dcpa, now) >= self.cfg.avoid_distance_m or tcpa > self.cfg.avoid_horizon_s:
                continue
            up = dz > 1.0 or (abs(dz) <= 1.0 and self.id > o.id)
            if t >= self.avoid_until:
                self._event(t, f"avoid {o.id}: turn right, {'climb' if up else 'descend'} "
                               f"(cpa {dcpa:.0f} m in {tcpa:.0f} s)")
                self.avoid_heading = own.heading + math.radians(self.cfg.avoid_turn_deg)
                floor = self.airport.field_elevation + units.ft_to_m(500)
                step = units.ft_to_m(self.cfg.avoid_vertical_ft)
                self.avoid_altitude = own.alt + step if up else max(own.alt - step, floor)
            self.avoid_until = t + self.cfg.avoid_s
            return

    # -- decisions ------------------------------------------------------------------
    def _assess(self, t: float, own: AircraftState, view) -> None:
        traffic = self._traffic(view)
        self._right_of_way(t, own, traffic)
        if self.intent != "arrival":
            return
        leg = self.leg
        if leg in FINAL_LEGS:
            self._go_around_if_needed(t, own, traffic)
            return
        gap = self._gap_to_traffic_ahead(own, traffic)
        if gap is None or gap >= self.style.spacing_s:
            return
        deficit = self.style.spacing_s - gap
        if leg in ARRIVAL_LEGS and not self.orbiting and self.orbits < self.cfg.max_orbits:
            self.orbiting = True
            self.orbits += 1
            self.orbit_turned = 0.0
            self._event(t, f"360 for spacing ({gap:.0f} s behind)")
        elif leg == "downwind":
            max_ext = units.nm_to_m(self.cfg.max_extension_nm)
            extra = min(deficit * self.style.rules.pattern_speed, max_ext - self.extension)
            if extra > 50.0:
                self.extension += extra
                self._event(t, f"extend downwind {self.extension:.0f} m ({gap:.0f} s behind)")
                self._replan_downwind(own)

    def _go_around_if_needed(self, t, own, traffic) -> None:
        u, v = self.runway.to_runway(own.east, own.north)
        my_eta = max(-u, 0.0) / max(own.horizontal_speed, 1.0)
        for o in traffic:
            if o.on_runway and my_eta < self.cfg.runway_occupancy_s:
                return self.go_around(t, own, f"runway occupied by {o.id}")
            d = math.hypot(o.state.east - own.east, o.state.north - own.north)
            if not o.on_runway and d < self.cfg.final_separation_m and \
                    abs(o.state.alt - own.alt) < units.ft_to_m(self.cfg.conflict_vertical_ft):
                ou, ov = self.runway.to_runway(o.state.east, o.state.north)
                if ou > u:   # the other is ahead of us on the approach
                    return self.go_around(t, own, f"too close behind {o.id} ({d:.0f} m)")

    def go_around(self, t: float, own: AircraftState, why: str) -> None:
        self.go_arounds += 1
        self.extension = 0.0
        self._event(t, f"go around: {why}")
        self._follow(self.airport.circuit_route(self.runway, self.style.rules), own)

    def _right_of_way(self, t: float, own: AircraftState, traffic: list[Traffic]) -> None:
        """Give way (a turn to the right for a while) when the rules say so."""
        if t < self.give_way_until:
            return
        mine = own.ground_velocity()
        for o in traffic:
            if o.on_runway or abs(o.state.alt - own.alt) > units.ft_to_m(self.cfg.conflict_vertical_ft):
                continue
            tcpa, dcpa = time_to_closest_approach(own.position, mine, o.state.position,
                                                  o.state.ground_velocity())
            if not (0 < tcpa <= self.cfg.conflict_horizon_s and dcpa < self.cfg.conflict_distance_m):
                continue
            if self._has_right_of_way(own, o):
                continue
            self.give_way_heading = own.heading + math.radians(self.cfg.give_way_turn_deg)
            self.give_way_until = t + self.cfg.give_way_s
            self._event(t, f"give way to {o.id} (cpa {dcpa:.0f} m in {tcpa:.0f} s)")
            return

    def _has_right_of_way(self, own: AircraftState, o: Traffic) -> bool:
        bearing = math.atan2(o.state.east - own.east, o.state.north - own.north)
        rel = units.wrap_pi(bearing - own.heading)             # where the other is, from our nose
        closing = units.wrap_pi(o.state.heading - own.heading)
        other_on_final = self._on_final(o.state)
        if other_on_final and not self._on_final(own):
            return False                                        # landing traffic first
        if self._on_final(own) and not other_on_final:
            return True
        if abs(closing) > math.radians(160) and abs(rel) < math.radians(20):
            return False                                        # head-on: both turn right
        if abs(closing) < math.radians(50) and abs(rel) < math.radians(70):
            return False                                        # overtaking: we pass on the right
        if abs(closing) < math.radians(50):
            return True                                         # being overtaken
        return rel < 0                                          # converging: the one on the right has it

    def _on_final(self, s: AircraftState) -> bool:
        u, v = self.runway.to_runway(s.east, s.north)
        aligned = abs(units.wrap_pi(s.heading - self.runway.heading)) < math.radians(30)
        return aligned and -units.nm_to_m(3) < u < 0 and abs(v) < 300.0

    def _gap_to_traffic_ahead(self, own: AircraftState, traffic: list[Traffic]) -> float | None:
        """Seconds between the aircraft landing just before us and us, at the
        threshold; None when nobody is landing before us."""
        mine = self._my_eta(own)
        ahead = []
        for o in traffic:
            if o.on_runway:
                continue
            other = self._eta_of(o.state)
            if other < mine or (other == mine and o.id < self.id):
                ahead.append(mine - other)
        return min(ahead) if ahead else None

    def _my_eta(self, own: AircraftState) -> float:
        """Time to the threshold along the rest of my own route (it knows my
        extension or go-around)."""
        rest = [w for w in self.follower.route[self.follower.index:] if w.leg != "rollout"]
        pts = np.array([[own.east, own.north]] + [[w.east, w.north] for w in rest])
        return float(np.sum(np.hypot(*np.diff(pts, axis=0).T))) / self.style.rules.pattern_speed

    def _eta_of(self, s: AircraftState) -> float:
        """Time to the threshold of another aircraft, judged as a pilot does,
        from where it is in the pattern: on final, on base, on the downwind
        (abeam or beyond the normal base turn: it turns base now), or else
        still arriving (a pattern from where it is)."""
        r = self.style.rules
        u, v = self.runway.to_runway(s.east, s.north)
        off = units.wrap_pi(s.heading - self.runway.heading)
        u_base = -max(r.downwind_offset / math.tan(r.base_angle), r.min_final)
        near_pattern_height = abs(s.alt - self.airport.pattern_altitude) < units.ft_to_m(400)
        if u < 0 and abs(v) < 300 and abs(off) < math.radians(30):
            dist = -u                                                  # final
        elif u < 0 and 0 < v < r.downwind_offset + 600 and abs(abs(off) - math.pi / 2) < math.radians(40):
            dist = v - u                                               # base
        elif near_pattern_height and abs(v - r.downwind_offset) < 700 and \
                abs(abs(off) - math.pi) < math.radians(40) and u < self.runway.length:
            dist = max(u - u_base, 0.0) + v + abs(min(u, u_base))      # downwind
        else:
            route = self.airport.pattern_route(self.runway, np.array([s.east, s.north]), r, s.heading)
            pts = np.array([[s.east, s.north]] + [[w.east, w.north] for w in route if w.leg != "rollout"])
            dist = float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))
        return dist / r.pattern_speed

    def _traffic(self, view) -> list[Traffic]:
        scene = view.scene()
        return [Traffic(a.id, a.state, not a.airborne) for a in scene.others]

    # -- routes -----------------------------------------------------------------------
    def _follow(self, route, own: AircraftState) -> None:
        r = self.style.rules
        self.follower = RouteFollower(route, own.east, own.north, own.alt, r.max_bank,
                                      r.max_climb_rate, r.intercept_distance)

    def _replan_downwind(self, own: AircraftState) -> None:
        rules = replace(self.style.rules,
                        base_extension=self.style.rules.base_extension + self.extension)
        route = self.airport.pattern_route(self.runway, np.array([own.east, own.north]),
                                           rules, own.heading)
        downwind = [w for w in route if w.leg not in ARRIVAL_LEGS]
        self._follow(downwind, own)

    def _event(self, t: float, what: str) -> None:
        self.events.append((t, what))
