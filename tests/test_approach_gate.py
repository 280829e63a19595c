"""The stabilised-approach gate: below the type's gate height an aircraft is
established on the final (aligned, on the glide path, on speed) or goes
around, wherever it is."""
import math
from dataclasses import replace

import numpy as np
import pytest

from companion import units
from companion.aircraft import ApproachProfile
from companion.autonomy.approach import unstabilised
from companion.autonomy.pilot import Landing, PlannerPilot
from companion.sorts import make_planner
from companion.types import Agent, AircraftState, Scene


@pytest.fixture(scope="module")
def approach():
    return ApproachProfile.load()


def on_final(airport, rw, distance, height_ft, speed_kt=65.0, lateral=0.0, heading_off_deg=0.0):
    e, n = rw.from_runway(-distance, lateral)
    return AircraftState(0.0, float(e), float(n), airport.field_elevation + units.ft_to_m(height_ft),
                         (rw.heading + math.radians(heading_off_deg)) % (2 * math.pi), units.kt_to_mps(speed_kt))


def glide_ft(approach, distance):
    return units.m_to_ft((approach.aim_distance + distance) * math.tan(approach.glide_slope))


def test_the_c172p_gate_is_300_ft_below_where_its_pattern_rolls_out_on_final(airport, rules, approach):
    assert approach.stabilised_height == pytest.approx(units.ft_to_m(300))
    # the type's reference pattern is on the final, aligned, above the gate
    rw = airport.runway("26")
    start = on_final(airport, rw, -8000, 1500, heading_off_deg=180)
    path = airport.pattern_path(rw, start, replace(rules, base_extension=approach.base_extension))
    pts = path.points
    u, v = rw.to_runway(pts[:, 0], pts[:, 1])
    at_gate = int(next(i for i in range(len(pts)) if pts[i, 2] - airport.field_elevation < approach.stabilised_height
                       and u[i] < 0))
    assert abs(v[at_gate]) < 50 and u[at_gate] < -1000


def test_established_on_speed_and_path_passes(airport, approach):
    rw = airport.runway("26")
    s = on_final(airport, rw, 1200, glide_ft(approach, 1200))
    assert unstabilised(rw, s, airport.field_elevation, approach) is None


@pytest.mark.parametrize("case, kwargs, word", [
    ("off the centreline", dict(lateral=300.0), "not established"),
    ("crossing the final at 40 deg", dict(heading_off_deg=40.0), "not established"),
    ("fast", dict(speed_kt=100.0), "fast"),
    ("slow", dict(speed_kt=50.0), "slow"),
    ("low", dict(height_ft_delta=-200.0), "low"),
])
def test_unstabilised_below_the_gate(airport, approach, case, kwargs, word):
    rw = airport.runway("26")
    delta = kwargs.pop("height_ft_delta", 0.0)
    s = on_final(airport, rw, 1200, glide_ft(approach, 1200) + delta, **kwargs)
    why = unstabilised(rw, s, airport.field_elevation, approach)
    assert why is not None and word in why, case


def test_steep_below_the_gate_within_the_height_allowance_is_not_established(airport, approach):
    """300 m out at 280 ft: inside the 250-ft allowance above the glide path,
    but 8 deg to the aim point: the gate sends it round."""
    rw = airport.runway("26")
    s = on_final(airport, rw, 300, 280)
    assert "not established" in unstabilised(rw, s, airport.field_elevation, approach)


def test_low_anywhere_off_the_final_is_unstabilised_but_not_above_the_gate_or_over_the_runway(airport, approach):
    rw = airport.runway("26")
    field_side = on_final(airport, rw, 1200, 250, lateral=1400.0, heading_off_deg=90)   # a base turned low
    assert "not established" in unstabilised(rw, field_side, airport.field_elevation, approach)
    high = on_final(airport, rw, 4500, 600, lateral=400.0)
    over_runway = on_final(airport, rw, -800, 100)
    for s in (high, over_runway):
        assert unstabilised(rw, s, airport.field_elevation, approach) is None


def test_the_gates_go_around_climbs_out_then_the_planner_flies_the_circuit(ctx, airport, rules, approach):
    """Below the gate off the final: climb out on the runway heading to the
    go-around height, then the circuit from up there (left to the planner
    from the gate, one aircraft flew 150 s at 100 ft AGL)."""
    from companion.autonomy.pilot import NEW_CIRCUIT, NEW_PATTERN
    rw = airport.runway("26")
    own = on_final(airport, rw, 1200, glide_ft(approach, 1200), lateral=300.0)
    ctx.set_reference_path("OWN", airport.pattern_path("26", own, rules))
    old_path = ctx.reference_path(Agent("OWN", own, "26"))
    pilot = PlannerPilot("OWN", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead,
                         1.0, Landing(airport, rw, approach))
    step = pilot.step(0.0, own, lambda: Scene(0.0, Agent("OWN", own, "26"), ()))
    assert not step.hand_over and pilot.climbing_out and step.decision is None
    whats = [what for _, what in pilot.events]
    assert any(w.startswith("unstabilised: not established") and w.endswith("go around") for w in whats)
    assert NEW_PATTERN not in whats and pilot.go_arounds == 1
    # the climb-out's targets: the runway heading, climbing to the go-around height
    tg = step.targets
    assert tg.heading == pytest.approx(rw.heading) and tg.climb_rate == pytest.approx(approach.go_around_climb)
    assert tg.altitude == pytest.approx(airport.field_elevation + approach.go_around_height)
    # still below the gate a second later: one go-around, not one a second
    step = pilot.step(1.0, own, lambda: Scene(1.0, Agent("OWN", own, "26"), ()))
    assert pilot.go_arounds == 1 and pilot.climbing_out and step.targets.heading == pytest.approx(rw.heading)
    # at the go-around height: the circuit from there, which the planner decides on at once
    up = replace(own, t=60.0, alt=airport.field_elevation + approach.go_around_height)
    pilot.step(60.0, up, lambda: Scene(60.0, Agent("OWN", up, "26"), ()))
    assert not pilot.climbing_out and NEW_CIRCUIT in [what for _, what in pilot.events]
    assert NEW_PATTERN not in [what for _, what in pilot.events]
    step = pilot.step(60.0, up, lambda: Scene(60.0, Agent("OWN", up, "26"), ()))
    path = ctx.reference_path(Agent("OWN", up, "26"))
    assert step.decision is not None and path is not old_path
    assert [path.leg_names[k] for k in dict.fromkeys(path.leg)][:3] == ["upwind", "crosswind", "downwind"]
    assert pilot.go_arounds == 1
    # aligned instead: the handover to the AUTO landing
    pilot2 = PlannerPilot("OWN", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead,
                          1.0, Landing(airport, rw, approach))
    e, n = rw.from_runway(-1200, 0.0)
    ok = replace(own, east=float(e), north=float(n))
    assert pilot2.step(0.0, ok, lambda: Scene(0.0, Agent("OWN", ok, "26"), ())).hand_over


def test_a_climb_out_ended_short_of_the_threshold_flies_the_circuit_not_a_straight_in(ctx, airport, rules,
                                                                                      approach):
    """A go-around at the gate 1.7 km out reaches its height still short of
    the threshold, aligned: a pattern from there would be a straight-in from
    750 ft AGL over the threshold (it dived and climbed out again, seed 11 of
    the lossy-link flight). The circuit flies upwind past the departure end,
    turns crosswind and downwind, and comes back at pattern altitude."""
    rw = airport.runway("26")
    up = on_final(airport, rw, 150, 750)
    straight_in = airport.pattern_path(rw, up, rules)
    assert straight_in.leg_names[straight_in.leg[0]] == "final"
    path = airport.circuit_path(rw, up, rules)
    u, v = rw.to_runway(path.points[:, 0], path.points[:, 1])
    legs = [path.leg_names[k] for k in path.leg]
    crosswind = legs.index("crosswind")
    assert legs[0] == "upwind" and u[crosswind] > rw.length, "crosswind past the departure end"
    downwind = [i for i, leg in enumerate(legs) if leg == "downwind"]
    assert all(abs(v[i] - rules.downwind_offset) < 100.0 for i in downwind if 0 < u[i] < rw.length)
    abeam = min(downwind, key=lambda i: abs(u[i] - rw.length / 2))
    assert path.points[abeam, 2] == pytest.approx(airport.pattern_altitude, abs=5.0)
    assert legs[-1] == "rollout" and "final" in legs
    # past the usual crosswind turn already (a long climb-out): crosswind just ahead, no turn back
    far = on_final(airport, rw, -(rw.length + 1500.0), 800)
    far_path = airport.circuit_path(rw, far, rules)
    u_far, _ = rw.to_runway(far_path.points[:, 0], far_path.points[:, 1])
    turn = [far_path.leg_names[k] for k in far_path.leg].index("crosswind")
    assert 0 < turn and np.all(np.diff(u_far[:turn + 1]) > 0), "straight on to the crosswind turn"


def test_handed_over_the_gate_still_holds_on_speed_and_path_but_not_the_funnels_last_200_m(airport, approach):
    """After the handover the AUTO landing flies the centreline: the gate asks
    for speed and glide path only, down to the threshold (the funnel ends 200 m
    before it, where the gate before a handover would say not established)."""
    rw = airport.runway("26")
    fast = on_final(airport, rw, 1200, glide_ft(approach, 1200), speed_kt=100.0)
    # 250 ft above the path is below the 300-ft gate only with an aim point nearer than the c172p's
    near_aim = replace(approach, aim_distance=150.0)
    high = on_final(airport, rw, 50, glide_ft(near_aim, 50) + 258)
    short = on_final(airport, rw, 100, glide_ft(approach, 100))
    assert "fast" in unstabilised(rw, fast, airport.field_elevation, approach, handed_over=True)
    assert "high" in unstabilised(rw, high, airport.field_elevation, near_aim, handed_over=True)
    assert "not established" in unstabilised(rw, short, airport.field_elevation, approach)
    assert unstabilised(rw, short, airport.field_elevation, approach, handed_over=True) is None


def test_fast_on_the_final_slows_before_the_handover_and_goes_around_fast_below_the_gate(ctx, airport, rules,
                                                                                        approach):
    """Handed over at 106 kt above the gate, one aircraft flew the AUTO final at
    95 kt, floated in the flare and ran off the end (light gusts, seed 91). In
    the funnel the targets are slowed to the approach speed and the handover
    waits until on speed; handed over, the gate still applies and its
    go-around climbs out."""
    from companion.aircraft import FINAL_SPEED_MARGIN
    rw = airport.runway("26")
    fast = on_final(airport, rw, 2400, glide_ft(approach, 2400), speed_kt=106.0)
    ctx.set_reference_path("OWN", airport.pattern_path("26", fast, rules))
    pilot = PlannerPilot("OWN", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead,
                         1.0, Landing(airport, rw, approach))
    scene = lambda s: (lambda: Scene(s.t, Agent("OWN", s, "26"), ()))     # noqa: E731
    step = pilot.step(0.0, fast, scene(fast))
    assert not step.hand_over and step.decision is not None
    assert step.targets.airspeed == pytest.approx(approach.approach_speed + FINAL_SPEED_MARGIN)
    slowed = replace(on_final(airport, rw, 2000, glide_ft(approach, 2000), speed_kt=78.0), t=10.0)
    assert pilot.step(10.0, slowed, scene(slowed)).hand_over
    on_speed = replace(on_final(airport, rw, 1200, glide_ft(approach, 1200), speed_kt=70.0), t=20.0)
    step = pilot.step(20.0, on_speed, scene(on_speed))
    assert step.go_around is None and pilot.go_arounds == 0
    gusted = replace(on_final(airport, rw, 1100, glide_ft(approach, 1100), speed_kt=95.0), t=21.0)
    step = pilot.step(21.0, gusted, scene(gusted))
    assert step.go_around is not None and step.go_around.startswith("unstabilised: fast")
    assert pilot.climbing_out and pilot.go_arounds == 1 and not pilot.handed_over
    assert step.targets.heading == pytest.approx(rw.heading)


def _track(rw, airport, start_u, start_v, end_u, end_v, ft0, ft1, n=21):
    u, v = np.linspace(start_u, end_u, n), np.linspace(start_v, end_v, n)
    e, nn = rw.from_runway(u, v)
    z = airport.field_elevation + units.ft_to_m(np.linspace(ft0, ft1, n))
    return np.stack([e, nn, z], axis=-1)


def test_with_the_stabilised_floor_the_tree_descends_below_the_gate_only_on_the_final(params, airport, rules,
                                                                                          approach, costmap):
    """Below the type's gate (300 ft) off the final the aircraft would have to
    go around, so no planned track goes there: a descent through it on a base
    leg is pruned, the same descent on the final is not, an aircraft already
    lower (after a go-around) may hold its height, and with the floor off (or
    no approach: the kinematic world) nothing changes."""
    from companion.aircraft import Performance
    from companion.sorts import PlanningContext
    rw = airport.runway("26")
    tracks = np.stack([
        _track(rw, airport, -1500, 900, -1500, 300, 350, 250),    # base leg, descending through 300 ft
        _track(rw, airport, -1500, 0, -900, 0, 350, 250),         # on the final, aligned
        _track(rw, airport, -1500, 900, -1500, 300, 250, 250),    # off the final, already low, level
        _track(rw, airport, -1500, 900, -1500, 300, 250, 200),    # ... and descending further
        _track(rw, airport, -1500, 900, -1500, 300, 600, 400),    # above the gate and its margin
        _track(rw, airport, -1500, 900, -1500, 300, 450, 350),    # above the gate, into its 100-ft margin
    ])
    gate = np.zeros(len(tracks), dtype=int)
    perf = Performance.load()
    on = PlanningContext(replace(params, stabilised_floor=True).for_aircraft(perf, approach), airport, rules, costmap)
    assert on.params.stabilised_height == pytest.approx(units.ft_to_m(300))
    assert on.above_floor(tracks, gate, rw).tolist() == [False, True, True, False, True, False]
    for p in (params.for_aircraft(perf, approach), replace(params, stabilised_floor=True).for_aircraft(perf),
              params):
        assert PlanningContext(p, airport, rules, costmap).above_floor(tracks, gate, rw).all()
    # headed across the final inside the funnel is not on the final
    across = _track(rw, airport, -1200, 150, -1200, -150, 350, 250)[None]
    assert not on.above_floor(across, np.zeros(1, dtype=int), rw)[0]


def test_with_the_stabilised_floor_nothing_fast_low_near_the_final(params, airport, rules, approach, costmap):
    """Handed to the gate at 85-119 kt, aircraft went round 'fast at 300 ft':
    too late to slow down. With the floor, below the gate + 300 ft near the
    final no track is faster than the approach speed + 10 kt (75 kt for the
    c172p); higher, beyond the threshold, or given no airspeeds, all stay."""
    from companion.aircraft import Performance
    from companion.sorts import PlanningContext
    rw = airport.runway("26")
    on = PlanningContext(replace(params, stabilised_floor=True).for_aircraft(Performance.load(), approach),
                         airport, rules, costmap)
    assert on.params.final_speed_cap == pytest.approx(units.kt_to_mps(75))
    speeds = units.kt_to_mps(np.array([110.0, 70.0]))
    gate = np.zeros(2, dtype=int)

    def kept(*track):
        t = _track(rw, airport, *track)
        return on.above_floor(np.stack([t, t]), gate, rw, speeds).tolist()
    assert kept(-2500, 1300, -2500, 500, 700, 550) == [False, True]       # a base leg, descending to 550 ft
    assert kept(-1800, 0, -1200, 0, 500, 450) == [False, True]           # on the final, in the funnel
    assert kept(-2500, 1300, -2500, 500, 1000, 950) == [True, True]      # the same base leg up high
    assert kept(rw.length + 200, 0, rw.length + 1500, 0, 450, 550) == [True, True]   # climbing out
    t = _track(rw, airport, -2500, 1300, -2500, 500, 700, 550)
    assert on.above_floor(np.stack([t, t]), gate, rw).tolist() == [True, True]


@pytest.mark.parametrize("distance, height_m, speed_kt, handed_over", [
    # handovers flown on the firmware (distance from the threshold; the aim point is 300 m past it)
    (2390.0, 146.0, 67.0, True),    # 3.1 deg (energy 3.2): landed 339 m past the threshold
    (2064.0, 103.0, 77.0, True),    # 2.5 deg, fast (energy 3.0): landed 359 m past
    (2212.0, 150.0, 81.0, True),    # 3.4 deg, fast (energy 4.1): landed 435 m past
    (1890.0, 171.0, 60.0, False),   # 4.5 deg, slow (no less by energy): landed 525 m past
    (1602.0, 131.0, 80.0, False),   # 3.9 deg, fast (energy 4.8): crossed the aim point 20 m up, 667 m past
    (1341.0, 153.0, 73.0, False),   # 5.3 deg (energy 5.9): flared 42 m up and crashed
    (400.0, 110.0, 65.0, False),    # 9 deg, inside the 250-ft allowance: floated 1.15 km
    (1341.0, 100.0, 65.0, True),    # the 5.3-deg case 53 m lower and on speed: 3.5 deg
])
def test_a_handover_is_refused_on_an_energy_path_much_steeper_than_the_glide_slope(
        airport, approach, distance, height_m, speed_kt, handed_over):
    """Height and speed above the approach speed are both height to lose:
    ArduPlane's slope landing does not capture the glide path from above."""
    from companion.autonomy.approach import short_final
    rw = airport.runway("26")
    state = on_final(airport, rw, distance, units.m_to_ft(height_m), speed_kt=speed_kt)
    assert short_final(rw, state, airport.field_elevation, approach) is handed_over
