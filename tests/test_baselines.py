"""The baselines a pilot would pick instead of SoRTS: reference following
with DO-365 DAA bands, and the pattern pilot with ArduPlane's ADS-B
avoidance on top."""
import math

import numpy as np
import pytest

from companion import units
from companion.airspace.arrivals import ring_arrival
from companion.autonomy.pilot import PlannerPilot
from companion.config import ConfigError
from companion.sorts import load_planner_params, make_planner
from companion.types import Agent, AircraftState, GuidedTargets, Scene
from companion.rules.well_clear import TERMINAL, violation
from sitl.experiments.config import SelfPlayConfig
from sitl.experiments.selfplay import Setup, run_episode
from sitl.traffic.avoidance import HIGH, LOW, NONE, AvoidanceParams, ArduPlaneAvoidance, AvoidingPilot
from sitl.traffic.pilots import PatternPilot, PilotConfig, PilotStyle


def at(airport, east, north, height_ft, heading_deg, speed_kt=90, climb=0.0, t=0.0):
    return AircraftState(t, east, north, airport.field_elevation + units.ft_to_m(height_ft),
                         math.radians(heading_deg) % (2 * math.pi), units.kt_to_mps(speed_kt), climb)


# -- reference following + DAA bands ---------------------------------------------------------
def test_daa_in_an_empty_sky_flies_the_reference_primitive(ctx, airport):
    ego = at(airport, 0.0, -6000.0, 1500, 0)
    scene = Scene(0.0, Agent("e", ego, "26"), ())
    d = make_planner("daa", ctx).decide(scene)
    assert d.info["band"] == "none" and d.info["conflicts"] == 0
    assert d.action == ctx.reference_action(scene)


def test_daa_leaves_the_reference_for_the_closest_conflict_free_band(ctx, airport):
    ego = at(airport, 0.0, -6000.0, 1500, 0)
    scene0 = Scene(0.0, Agent("e", ego, "26"), ())
    ref = ctx.reference_action(scene0)
    # head-on, same height, 2.5 km ahead: the reference primitive violates well clear within 45 s
    intruder = at(airport, 0.0, -3500.0, 1500, 180)
    scene = Scene(0.0, Agent("e", ego, "26"), (Agent("i", intruder, "26"),))
    d = make_planner("daa", ctx).decide(scene)
    assert d.info["band"] == "none" and d.info["conflicts"] > 0
    assert d.action != ref and bool(d.root.valid[d.action]) and not bool(d.root.valid[ref])
    # the chosen primitive, then straight on, keeps well clear of the intruder flying on
    prims = ctx.primitives
    pos, _ = prims.rollout_state(ego)
    end_v = (pos[d.action, -1] - pos[d.action, -2]) / (prims.duration / (pos.shape[1] - 1))
    for t in range(0, 46):
        own = pos[d.action, min(t, pos.shape[1] - 1)] + max(t - prims.duration, 0) * end_v
        other = intruder.position + t * intruder.ground_velocity()
        assert not violation(other - own, np.zeros(3), TERMINAL)


def test_daa_ignores_an_aircraft_on_the_runway_and_keeps_its_primitive_while_clear(ctx, airport):
    ego = at(airport, 0.0, -6000.0, 1500, 0)
    rw = airport.runway("26")
    e, n = rw.from_runway(300.0, 0.0)
    on_runway = Agent("r", AircraftState(0.0, float(e), float(n), airport.field_elevation, rw.heading, 10.0),
                      "26", airborne=False)
    planner = make_planner("daa", ctx)
    d0 = planner.decide(Scene(0.0, Agent("e", ego, "26"), (on_runway,)))
    assert d0.info["conflicts"] == 0
    # a second later, from a slightly different state, the primitive in flight is kept (not re-chosen)
    later = AircraftState(1.0, ego.east + 3.0, ego.north + 45.0, ego.alt, ego.heading + 0.02, ego.airspeed)
    d1 = planner.decide(Scene(1.0, Agent("e", later, "26"), (on_runway,)))
    assert d1.action == d0.action


def test_daa_is_flown_every_second_without_the_sorts_guard(ctx, params):
    pilot = PlannerPilot("e", make_planner("daa", ctx), params.primitives, params.executor_lead)
    assert pilot.interval == 1.0 and pilot.guard is None
    sorts = PlannerPilot("s", make_planner("sorts", ctx), params.primitives, params.executor_lead)
    assert sorts.interval == params.primitives.duration and sorts.guard is not None


def test_a_broken_daa_section_is_named(tmp_path):
    from companion.sorts import DEFAULT_SORTS_PARAMS
    text = open(DEFAULT_SORTS_PARAMS).read().replace("alert_terminal_s = 45", "alert_terminal_s = -4")
    f = tmp_path / "sorts.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match="alert_terminal_s"):
        load_planner_params(f)


# -- pattern pilot + ArduPlane's ADS-B avoidance ---------------------------------------------
def _intruder(airport, ident, east, north, height_ft, heading_deg, speed_kt=90, airborne=True):
    return Agent(ident, at(airport, east, north, height_ft, heading_deg, speed_kt), "26", airborne=airborne)


def test_threat_levels_follow_arduplanes_distances_and_the_vertical_gate(airport):
    avd = ArduPlaneAvoidance(AvoidanceParams(), airport.field_elevation)
    own = at(airport, 0.0, 0.0, 1500, 0)
    head_on = _intruder(airport, "h", 0.0, 2000.0, 1500, 180)            # meets us in ~22 s
    assert avd.threat(own, [head_on], (0, 0))[0] == HIGH
    abeam = _intruder(airport, "w", 600.0, 2000.0, 1500, 180)            # passes 600 m abeam: warn only
    assert avd.threat(own, [abeam], (0, 0))[0] == LOW
    far = _intruder(airport, "f", 0.0, 5000.0, 1500, 180)                # beyond 30 s
    assert avd.threat(own, [far], (0, 0))[0] == NONE
    above = _intruder(airport, "a", 0.0, 2000.0, 1500 + 1200, 180)       # 366 m above: beyond W_DIST_Z
    assert avd.threat(own, [above], (0, 0))[0] == NONE
    a_bit_above = _intruder(airport, "b", 0.0, 2000.0, 1500 + 600, 180)  # 183 m above: beyond F_DIST_Z
    assert avd.threat(own, [a_bit_above], (0, 0))[0] == LOW
    parked = _intruder(airport, "p", 0.0, 500.0, 1500, 180, airborne=False)
    assert avd.threat(own, [parked], (0, 0))[0] == NONE


def test_on_a_high_threat_it_turns_away_perpendicular_and_climbs_if_above(airport):
    avd = ArduPlaneAvoidance(AvoidanceParams(), airport.field_elevation)
    own = at(airport, 0.0, 0.0, 1500, 0)
    # crossing from the east, westbound, 40 ft below us: passes ~70 m from us in ~25 s
    crossing = _intruder(airport, "x", 1200.0, 1100.0, 1460, 270)
    pilot = GuidedTargets(own.airspeed, 2.5, own.alt, own.heading, 3.0)
    out = avd.update(0.0, own, [crossing], (0, 0), False, pilot)
    assert out is not None
    # away from its track (it flies along north = 900, we are south of it): south
    assert abs(units.wrap_pi(out.heading - math.pi)) < math.radians(1)
    assert out.altitude == pytest.approx(own.alt + 10.0) and out.climb_rate == 2.5
    assert any("AVOID_ADSB x: perpendicular" in w for _, w in avd.events)


def test_no_action_in_the_landing_stage_nor_with_report_only(airport):
    own = at(airport, 0.0, 0.0, 1500, 0)
    head_on = _intruder(airport, "h", 0.0, 2000.0, 1500, 180)
    pilot = GuidedTargets(own.airspeed, 2.5, own.alt, own.heading, 3.0)
    avd = ArduPlaneAvoidance(AvoidanceParams(), airport.field_elevation)
    assert avd.update(0.0, own, [head_on], (0, 0), True, pilot) is None
    assert avd.level == HIGH, "the threat is seen, only no action is taken"
    report = ArduPlaneAvoidance(AvoidanceParams(f_action="report"), airport.field_elevation)
    assert report.update(0.0, own, [head_on], (0, 0), False, pilot) is None


def test_it_descends_only_above_rtl_altitude_and_recovers_two_seconds_after_the_threat(airport):
    p = AvoidanceParams(f_action="climb_descend")
    avd = ArduPlaneAvoidance(p, airport.field_elevation)
    pilot_low = at(airport, 0.0, 0.0, 250, 0)          # 76 m above the field: below RTL_ALTITUDE
    above_us = _intruder(airport, "u", 0.0, 1500.0, 400, 180)
    targets = GuidedTargets(pilot_low.airspeed, 2.5, pilot_low.alt, 0.0, 3.0)
    out = avd.update(0.0, pilot_low, [above_us], (0, 0), False, targets)
    assert out.altitude == pytest.approx(pilot_low.alt), "holds its height, does not descend near the ground"
    high = at(airport, 0.0, 0.0, 1500, 0)
    out = avd.update(1.0, high, [_intruder(airport, "u", 0.0, 1500.0, 1600, 180)], (0, 0), False, targets)
    assert out.altitude == pytest.approx(high.alt - 10.0)
    assert avd.update(2.0, high, [], (0, 0), False, targets) is not None, "HIGH held for 2 s"
    assert avd.update(3.5, high, [], (0, 0), False, targets) is None
    assert avd.level == NONE and avd.events[-1][1].startswith("AVOID_ADSB: clear")


def test_the_avoidance_file_names_a_bad_value(tmp_path):
    f = tmp_path / "avoidance.toml"
    f.write_text('[avd]\nF_ACTION = "dive"\n')
    with pytest.raises(ConfigError, match="F_ACTION"):
        AvoidanceParams.load(f)
    assert AvoidanceParams.load().f_dist_xy == 300.0


def test_the_avoiding_pilot_keeps_one_record_of_the_pilot_and_the_avoidance(airport, rules):
    cfg = PilotConfig.load()
    rw = airport.runway("26")
    start = ring_arrival(airport, math.radians(200), 10000, units.ft_to_m(1500), rules.enroute_speed)
    style = PilotStyle.draw(np.random.default_rng(3), rules, cfg)
    ap = AvoidingPilot(PatternPilot("A1", airport, style, cfg, start, rw), AvoidanceParams())
    assert ap.events is ap.pilot.events and ap.leg == ap.pilot.leg


@pytest.mark.parametrize("planner", ["daa", "pattern-avoid"])
def test_a_self_play_episode_flies_each_baseline(planner, airport, rules, params, costmap):
    setup = Setup(airport=airport, rules=rules, params=params, config=SelfPlayConfig.load(), costmap=costmap,
                  planner=planner, pilots=PilotConfig.load())
    ep = run_episode(setup, 3, 5, 1)
    assert [a["planner"] for a in ep["agents"]] == [planner] * 3
    assert all(a["outcome"] in ("success", "los", "timeout", "offtrack", "ground") for a in ep["agents"])
    assert sum(a["outcome"] == "success" for a in ep["agents"]) >= 2, "a baseline still lands most arrivals"
