"""The end of an arrival: the handover to the autopilot's AUTO landing on a
short final, the landing mission it flies, and the missed approach (the
climb-out) when an aircraft reaches the runway without a handover.

ArduPlane's own ADS-B avoidance does nothing in the landing stage, so the
go-around is the companion's job; the same rules fly the SITL's in-process
traffic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .. import units
from ..aircraft import ApproachProfile
from ..airspace.airport import Airport, Runway
from ..link.mavlink import ML
from ..rules.separation import time_to_closest_approach
from ..types import Agent, AircraftState, GuidedTargets, MissionItem

# fixes on the extended centreline (m before the threshold, on the glide path) ahead of the landing:
# the handover makes the first one ahead of the aircraft current, so that ArduPlane's landing line
# (from the previous waypoint to the aim point; from wherever the aircraft is when an item is made
# current) is the centreline and not a line from the handover point across the runway
FINAL_FIXES_M = (3000.0, 2000.0, 1400.0, 900.0, 500.0)
HANDOVER_LEAD_M = 250.0        # the fix handed over to is at least this far ahead of the aircraft
# a handover happens in the final approach funnel (Runway.in_final_funnel) ...
SHORT_FINAL_ABOVE_PATH_M = units.ft_to_m(250)   # ... and no higher than this above the glide path,
# nor on an energy path to the aim point steeper than this above the glide slope: the height plus
# any speed above the approach speed as height (ArduPlane's TECS turns the one into the other),
# because its slope landing does not capture the path from above. On the firmware, handovers at
# 1.8-4.1 deg landed 240-440 m past the threshold; at 4.5 deg (slow) it landed 525 m past; at 4.8
# (3.9 by height alone) it crossed the aim point 20 m up and landed 667 m past; at 5.9 (5.3) it
# flared 42 m up and crashed; at 10 deg it floated 1.15 km. (With 1.0 deg the home autopilot's
# flights, handed over at 3.5-4.7 deg, went round.)
SHORT_FINAL_STEEPER = math.radians(1.2)
# below the stabilised-approach gate, a path by height alone this much steeper is not established
GATE_STEEPER = math.radians(3.0)
# a missed approach: over the runway, within this of the centreline and this
# far below the go-around height, without a handover
MISSED_LATERAL_M = 500.0
MISSED_BELOW_GO_AROUND_M = units.ft_to_m(300)
CLIMB_OUT_BANK = math.radians(10)      # heading corrections only, wings nearly level
CLIMB_OUT_CAPTURE_M = 15.0             # this near the go-around height the climb-out is over


def short_final(runway: Runway, state: AircraftState, field_elevation: float,
                approach: ApproachProfile) -> bool:
    """Established on a short final, aligned and not far above the glide path
    to the aim point, with no more energy than the landing can lose: where an
    aircraft hands over to the AUTO landing."""
    if not established(runway, state, field_elevation, approach):
        return False
    to_aim = approach.aim_for(runway) - runway.to_runway(state.east, state.north)[0]
    height = energy_height(state, state.alt - field_elevation, approach)
    return bool(height < to_aim * math.tan(approach.glide_slope + SHORT_FINAL_STEEPER))


def established(runway: Runway, state: AircraftState, field_elevation: float, approach: ApproachProfile,
                steeper: float | None = None) -> bool:
    """In the final approach funnel, aligned, no higher than
    SHORT_FINAL_ABOVE_PATH_M above the glide path and, given `steeper`, on a
    path to the aim point by height no steeper than the glide slope + it
    (speed aside)."""
    u, _ = runway.to_runway(state.east, state.north)
    to_aim = approach.aim_for(runway) - u
    height = state.alt - field_elevation
    return bool(runway.in_final_funnel(state.east, state.north, state.heading)
                and height < to_aim * math.tan(approach.glide_slope) + SHORT_FINAL_ABOVE_PATH_M
                and (steeper is None or height < to_aim * math.tan(approach.glide_slope + steeper)))


def energy_height(state: AircraftState, height: float, approach: ApproachProfile) -> float:
    """The height plus any airspeed above the approach speed as height: what
    the landing has to lose on its way down the glide path (slower than that,
    the firmware did not trade height for speed: slow at 4.5 deg, it landed long)."""
    return height + max(state.airspeed ** 2 - approach.approach_speed ** 2, 0.0) / (2.0 * units.G)


STABLE_SPEED_MARGIN = units.kt_to_mps(20)     # faster than the approach speed by this: not stabilised
STABLE_SLOW_MARGIN = units.kt_to_mps(10)      # slower by this: not stabilised
STABLE_BELOW_PATH_M = units.ft_to_m(150)      # lower than the glide path by this: not stabilised


def on_speed(state: AircraftState, approach: ApproachProfile) -> bool:
    """Near the approach speed: the gate's speed criterion (not the
    handover's: the planner does not plan its speed on the final, and with
    it the demo's flight went round three times, fast at the gate)."""
    return approach.approach_speed - STABLE_SLOW_MARGIN <= state.airspeed <= \
        approach.approach_speed + STABLE_SPEED_MARGIN


def slowed_for_final(targets: GuidedTargets, runway: Runway, state: AircraftState,
                     approach: ApproachProfile) -> GuidedTargets:
    """Established on the final (in the funnel, aligned), a pilot slows to
    the approach speed: the primitives' airspeeds are 60-120 kt, and handed
    over at 100 kt the AUTO landing (idle on a 3 deg path, ~1 kt/s) was
    still at 90 kt at the gate."""
    cap = approach.final_speed_cap
    if targets.airspeed <= cap or not runway.in_final_funnel(state.east, state.north, state.heading):
        return targets
    return replace(targets, airspeed=cap)


def unstabilised(runway: Runway, state: AircraftState, field_elevation: float,
                 approach: ApproachProfile, handed_over: bool = False) -> str | None:
    """The stabilised-approach gate: below `stabilised_height` an aircraft is
    on the final, established for the handover (aligned, not high), not low
    on the glide path and near the approach speed; anywhere else that low
    (a base turned too low, a descent short of the field) it goes around.
    Handed over to the AUTO landing (which flies the centreline to the
    threshold), it is on speed and neither high nor low on the glide path.
    Over the runway the missed approach decides. None: stabilised, or above
    the gate."""
    height = state.alt - field_elevation
    if height >= approach.stabilised_height:
        return None
    u, v = runway.to_runway(state.east, state.north)
    if 0.0 <= u <= runway.length and abs(v) < MISSED_LATERAL_M:
        return None                              # over the runway: the missed approach's case
    ft = units.m_to_ft(height)
    if not handed_over and not established(runway, state, field_elevation, approach, GATE_STEEPER):
        err = abs(math.remainder(state.heading - runway.heading, 2 * math.pi))
        return (f"not established at {ft:.0f} ft AGL ({-u:.0f} m out, {abs(v):.0f} m off the "
                f"centreline, {math.degrees(err):.0f} deg off its heading)")
    if not on_speed(state, approach):
        fast = state.airspeed > approach.approach_speed
        return f"{'fast' if fast else 'slow'} at {ft:.0f} ft AGL ({units.mps_to_kt(state.airspeed):.0f} kt)"
    glide_height = (approach.aim_for(runway) - u) * math.tan(approach.glide_slope)
    if height < glide_height - STABLE_BELOW_PATH_M:
        return f"low at {ft:.0f} ft AGL ({units.m_to_ft(glide_height - height):.0f} ft below the glide path)"
    if height > glide_height + SHORT_FINAL_ABOVE_PATH_M:      # (before the handover: short_final's)
        return f"high at {ft:.0f} ft AGL ({units.m_to_ft(height - glide_height):.0f} ft above the glide path)"
    return None


def missed_approach(runway: Runway, state: AircraftState, field_elevation: float,
                    approach: ApproachProfile) -> bool:
    """Over the runway, low, and not handed over: whatever the planner had in
    mind, this is no landing (it would fly on at treetop height)."""
    u, v = runway.to_runway(state.east, state.north)
    height = state.alt - field_elevation
    return 0.0 < u < runway.length and abs(v) < MISSED_LATERAL_M and \
        height < approach.go_around_height - MISSED_BELOW_GO_AROUND_M


def climb_out_targets(runway: Runway, field_elevation: float,
                      approach: ApproachProfile) -> GuidedTargets:
    """A go-around as pilots fly it: straight out on the runway heading,
    climbing to the go-around height."""
    return GuidedTargets(approach.go_around_speed, approach.go_around_climb,
                         field_elevation + approach.go_around_height, runway.heading,
                         units.G * math.tan(CLIMB_OUT_BANK))


def climb_out_done(state: AircraftState, field_elevation: float, approach: ApproachProfile) -> bool:
    return state.alt >= field_elevation + approach.go_around_height - CLIMB_OUT_CAPTURE_M


def landing_mission(airport: Airport, runway: Runway, approach: ApproachProfile) -> list[MissionItem]:
    """Home, the final fixes on the extended centreline (on the glide slope),
    and NAV_LAND on the centreline at the aim point past the threshold
    (ApproachProfile.aim_for: nearer the threshold on a short runway).
    Altitudes are MSL here; the upload sends them above home."""
    fr = airport.frame
    aim = approach.aim_for(runway)
    items = [MissionItem(0, ML.MAV_CMD_NAV_WAYPOINT, fr.lat0_deg, fr.lon0_deg, airport.field_elevation)]
    legs = [(-d, ML.MAV_CMD_NAV_WAYPOINT) for d in FINAL_FIXES_M] + [(aim, ML.MAV_CMD_NAV_LAND)]
    for seq, (u, cmd) in enumerate(legs, 1):
        e, n = runway.from_runway(u, 0.0)
        lat, lon, _ = fr.to_geodetic(float(e), float(n), airport.field_elevation)
        alt = airport.field_elevation + max(aim - u, 0.0) * math.tan(approach.glide_slope)
        items.append(MissionItem(seq, cmd, lat, lon, alt))
    return items


LANDING_ITEM = len(FINAL_FIXES_M) + 1     # NAV_LAND's place in the landing mission


def handover_item(runway: Runway, state: AircraftState) -> int:
    """The item AUTO flies first at a handover: the first final fix at least
    HANDOVER_LEAD_M ahead of the aircraft (from it, the landing line is the
    centreline), or the landing itself when the aircraft is past them all."""
    u, _ = runway.to_runway(state.east, state.north)
    for seq, d in enumerate(FINAL_FIXES_M, 1):
        if -d >= u + HANDOVER_LEAD_M:
            return seq
    return LANDING_ITEM


@dataclass(frozen=True)
class GoAroundRules:
    """When an aircraft handed over to the AUTO landing goes around."""
    horizontal: float = 300.0            # m: another aircraft predicted this close ...
    vertical: float = units.ft_to_m(300)  # ... and this close in height ...
    horizon_s: float = 30.0              # ... within this time
    occupied_eta_s: float = 20.0         # the runway occupied when this close to the threshold
    lowest: float = units.ft_to_m(50)    # below this above the field: committed to land


def landing_conflict(runway: Runway, own: AircraftState, others: list[Agent], field_elevation: float,
                     rules: GoAroundRules = GoAroundRules(), wind_en=(0.0, 0.0)) -> str | None:
    """On final in AUTO: why to go around, or None. Straight-line prediction
    (on final nobody manoeuvres much): another airborne aircraft closer than
    the rules within their horizon, or an aircraft on the runway when we are
    about to cross the threshold."""
    if own.alt - field_elevation < rules.lowest:
        return None
    mine = own.ground_velocity(wind_en)
    u, _ = runway.to_runway(own.east, own.north)
    eta = -u / max(float(np.hypot(*mine[:2])), 1.0)
    for o in others:
        if not o.airborne:
            if 0.0 <= eta < rules.occupied_eta_s and runway.holds(o.state.east, o.state.north, runway.width):
                return f"runway occupied by {o.id}"
            continue
        theirs = o.state.ground_velocity(wind_en)
        t, d = time_to_closest_approach(own.position, mine, o.state.position, theirs)
        if t > rules.horizon_s:
            continue
        dz = abs((o.state.alt + theirs[2] * t) - (own.alt + mine[2] * t))
        if d < rules.horizontal and dz < rules.vertical:
            return f"traffic {o.id}: {d:.0f} m, {units.m_to_ft(dz):.0f} ft apart in {t:.0f} s"
    return None
