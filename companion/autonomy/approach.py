"""The end of an arrival: the handover to the autopilot's AUTO landing on a
short final, the landing mission it flies, and the missed approach (the
climb-out) when an aircraft reaches the runway without a handover.

ArduPlane's own ADS-B avoidance does nothing in the landing stage, so the
go-around is the companion's job; the same rules fly the SITL's in-process
traffic.
"""
from __future__ import annotations

import math

from .. import units
from ..aircraft import ApproachProfile
from ..airport import Airport, Runway
from ..link.mavlink import ML
from ..types import AircraftState, GuidedTargets, MissionItem

APPROACH_FIX_M = 2000.0        # the landing line starts this far out on the extended centreline
SHORT_FINAL_MIN_M = 200.0      # a handover happens between these distances before the threshold
SHORT_FINAL_MAX_M = 3000.0
SHORT_FINAL_LATERAL_M = 150.0  # ... this near the centreline
SHORT_FINAL_HEADING = math.radians(25)
SHORT_FINAL_ABOVE_PATH_M = units.ft_to_m(250)   # ... and no higher than this above the glide path
# a missed approach: over the runway, within this of the centreline and this
# far below the go-around height, without a handover
MISSED_LATERAL_M = 500.0
MISSED_BELOW_GO_AROUND_M = units.ft_to_m(300)
CLIMB_OUT_BANK = math.radians(10)      # heading corrections only, wings nearly level
CLIMB_OUT_CAPTURE_M = 15.0             # this near the go-around height the climb-out is over


def short_final(runway: Runway, state: AircraftState, field_elevation: float,
                approach: ApproachProfile) -> bool:
    """Established on a short final, aligned and not far above the glide path
    to the aim point: where an aircraft hands over to the AUTO landing."""
    u, v = runway.to_runway(state.east, state.north)
    err = abs(math.remainder(state.heading - runway.heading, 2 * math.pi))
    glide_height = (approach.aim_distance - u) * math.tan(approach.glide_slope)
    height = state.alt - field_elevation
    return (-SHORT_FINAL_MAX_M < u < -SHORT_FINAL_MIN_M and abs(v) < SHORT_FINAL_LATERAL_M
            and err < SHORT_FINAL_HEADING and height < glide_height + SHORT_FINAL_ABOVE_PATH_M)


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
    """Home, an approach fix on the extended centreline (on the glide slope),
    and NAV_LAND on the centreline `aim_distance` past the threshold. Flown
    from item 2 (the landing), the fix only defines the final course."""
    fr = airport.frame
    aim = approach.aim_distance
    items = [MissionItem(0, ML.MAV_CMD_NAV_WAYPOINT, fr.lat0_deg, fr.lon0_deg, airport.field_elevation)]
    for seq, (u, cmd) in enumerate(((-APPROACH_FIX_M, ML.MAV_CMD_NAV_WAYPOINT),
                                    (aim, ML.MAV_CMD_NAV_LAND)), 1):
        e, n = runway.from_runway(u, 0.0)
        lat, lon, _ = fr.to_geodetic(float(e), float(n), airport.field_elevation)
        alt = airport.field_elevation + max(aim - u, 0.0) * math.tan(approach.glide_slope)
        items.append(MissionItem(seq, cmd, lat, lon, alt))
    return items


LANDING_ITEM = 2      # the mission item the handover flies first
