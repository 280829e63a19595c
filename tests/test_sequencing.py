"""The runway sequence kept beyond the tree: arrivals ordered by their time to
the threshold, judged alike by everyone; one too close behind the aircraft
ahead flies a 360 on its arrival leg, which its reference path holds, for
the 360's time, then the path resumes."""
import math

import numpy as np
import pytest

from companion import units
from companion.aircraft import ApproachProfile
from companion.airspace.arrivals import ring_arrival
from companion.autonomy.pilot import Landing, PlannerPilot
from companion.autonomy.sequencing import ORBIT_DONE, ORBIT_EVENT, ORBIT_LEG, Sequencer, with_orbit
from companion.aircraft import Performance
from companion.sorts import PlanningContext, make_planner
from companion.types import Agent, AircraftState, Scene


@pytest.fixture
def ctx(params, airport, rules, costmap):
    """The planner for the c172p: its 85-s landing gap is what the sequence keeps."""
    typed = params.for_aircraft(Performance.load(), ApproachProfile.load())
    assert typed.landing_gap_s == 85
    return PlanningContext(typed, airport, rules, costmap)


def arrival(airport, ident, bearing_deg, radius_m, t=0.0):
    s = ring_arrival(airport, math.radians(bearing_deg), radius_m, units.ft_to_m(1500), units.kt_to_mps(100))
    return Agent(ident, s.__class__(t, s.east, s.north, s.alt, s.heading, s.airspeed), "26")


def test_the_orbit_is_a_full_circle_to_the_pattern_side_then_the_rest_of_the_path(ctx, airport):
    rw = airport.runway("26")
    a = arrival(airport, "A1", 200, 8000)
    path = ctx.reference_path(a)
    k = ctx.progress(a)
    bank = math.radians(20)
    orbit = with_orbit(path, k, a, bank, rw.pattern_side)
    n = int(np.count_nonzero(orbit.leg == orbit.leg_names.index(ORBIT_LEG)))
    circle = orbit.points[:n]
    v = float(path.speed[k])
    radius = v * v / (units.G * math.tan(bank))
    centre = circle[:, :2].mean(axis=0)
    assert np.allclose(np.hypot(*(circle[:, :2] - centre).T), radius, rtol=0.02)
    assert np.allclose(circle[0, :2], [a.state.east, a.state.north])
    # it sets off along the aircraft's heading (compass: east = sin, north = cos)
    step = circle[1, :2] - circle[0, :2]
    assert float(np.dot(step, [math.sin(a.state.heading), math.cos(a.state.heading)])) > 0.9 * np.hypot(*step)
    # left traffic turns left: the centre is on the left of the aircraft's heading
    left = np.array([-math.cos(a.state.heading), math.sin(a.state.heading)])
    assert rw.pattern_side == 1 and float(np.dot(centre - circle[0, :2], left)) == pytest.approx(radius, rel=0.02)
    # the 360 adds its own time (about 2 pi r / v), and then the path is what it was
    assert orbit.time[n] == pytest.approx(2 * math.pi * radius / v, rel=0.05)
    assert np.array_equal(orbit.points[n:], path.points[k:])
    assert orbit.leg_at(n) == path.leg_at(k)


def test_only_the_aircraft_behind_flies_a_360_and_the_path_resumes_after_it(ctx, airport):
    ahead = arrival(airport, "A1", 200, 8000)
    behind = arrival(airport, "A2", 200 + 35, 8400)     # a similar arrival, a little further out
    seq = {a.id: Sequencer(ctx.params.sequencing, ctx, a.id, 1) for a in (ahead, behind)}
    need = seq["A2"].delay_needed(Scene(0.0, behind, (ahead,)))
    assert need is not None and need[1] == "A1"
    assert 0.5 * seq["A2"].orbit_time(Scene(0.0, behind, (ahead,))) < need[0] < ctx.params.landing_gap_s
    assert seq["A1"].delay_needed(Scene(0.0, ahead, (behind,))) is None     # first in the order
    assert seq["A1"].check(Scene(0.0, ahead, (behind,))) is None
    before = ctx.reference_path(behind)
    why = seq["A2"].check(Scene(0.0, behind, (ahead,)))
    assert why.startswith(ORBIT_EVENT) and "needed behind A1" in why
    flying = ctx.reference_path(behind)
    assert flying is not before and flying.leg_at(ctx.progress(behind)) == ORBIT_LEG
    # the 360 lasts its time on the vehicle clock (it is not asked again meanwhile) ...
    ends = seq["A2"].orbit.ends_at
    assert seq["A2"].check(Scene(ends - 1.0, behind, (ahead,))) is None
    # ... then the path it interrupted resumes where it began
    assert seq["A2"].check(Scene(ends, behind, (ahead,))) == ORBIT_DONE
    assert ctx.reference_path(behind) is before and seq["A2"].orbits == 1


def test_at_most_max_orbits_per_arrival_and_none_once_in_the_pattern(ctx, airport):
    ahead = arrival(airport, "A1", 200, 8000)
    behind = arrival(airport, "A2", 235, 8400)
    s = Sequencer(ctx.params.sequencing, ctx, "A2", 1)
    t = 0.0
    for _ in range(ctx.params.sequencing.max_orbits):
        assert s.check(Scene(t, behind, (ahead,))).startswith(ORBIT_EVENT)
        t = s.orbit.ends_at
        assert s.check(Scene(t, behind, (ahead,))) == ORBIT_DONE
    assert s.check(Scene(t, behind, (ahead,))) is None                   # used up
    s.new_arrival()                                                      # a new pattern: a new arrival
    assert s.check(Scene(t, behind, (ahead,))).startswith(ORBIT_EVENT)
    # on the downwind (past the arrival legs) the tree's gap and the go-around are left to do it:
    # the same aircraft, as close behind, once its progress is on the downwind
    s2 = Sequencer(ctx.params.sequencing, ctx, "A2", 1)
    s2.delay_needed = lambda scene, others=None: (70.0, "A1")
    fresh = arrival(airport, "A2", 235, 8400)
    ctx.forget("A2")
    path = ctx.reference_path(fresh)
    assert s2.check(Scene(0.0, fresh, (ahead,))).startswith(ORBIT_EVENT)
    ctx.forget("A2")
    path = ctx.reference_path(fresh)
    k = int(np.flatnonzero(path.leg == path.leg_names.index("downwind"))[0]) + 5
    e, n, z = path.points[k]
    there = Agent("A2", fresh.state.__class__(0.0, float(e), float(n), float(z), float(path.track[k]),
                                              fresh.state.airspeed), "26")
    ctx.set_reference_path("A2", path, progress=k)
    s2.new_arrival()
    assert s2.check(Scene(0.0, there, (ahead,))) is None


def test_everyone_agrees_on_the_order(ctx, airport):
    """Each aircraft judges all, itself included, on the published pattern
    from the same positions: nobody thinks it is behind an aircraft that
    thinks it is behind it."""
    agents = [arrival(airport, f"A{i}", b, r) for i, (b, r) in enumerate([(10, 9000), (80, 8800), (150, 9100),
                                                                            (230, 8900), (300, 9050)], start=1)]
    behind_of = {}
    for a in agents:
        s = Sequencer(ctx.params.sequencing, ctx, a.id, 1)
        need = s.delay_needed(Scene(0.0, a, tuple(o for o in agents if o is not a)))
        behind_of[a.id] = need[1] if need else None
    assert sum(v is None for v in behind_of.values()) == 1                 # one is first
    for who, ahead in behind_of.items():
        assert ahead is None or behind_of[ahead] != who
    # the order is a chain from the first: following "who is ahead" never loops
    for who in behind_of:
        seen = set()
        while who is not None:
            assert who not in seen
            seen.add(who)
            who = behind_of[who]


def test_a_pilot_sequences_only_with_real_landings(ctx, airport, params):
    rw = airport.runway("26")
    approach = ApproachProfile.load()
    landing = PlannerPilot("A2", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead, 1.0,
                           Landing(airport, rw, approach))
    kinematic = PlannerPilot("A3", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead, 1.0)
    assert landing.sequencer is not None and kinematic.sequencer is None
    ahead = arrival(airport, "A1", 200, 8000)
    behind = arrival(airport, "A2", 235, 8400)
    step = landing.step(0.0, behind.state, lambda: Scene(0.0, behind, (ahead,)))
    assert step.decision is not None
    assert any(w.startswith(ORBIT_EVENT) for _, w in landing.events)
    assert ctx.reference_path(behind).leg_at(ctx.progress(behind)) == ORBIT_LEG


def test_the_third_in_a_close_trail_waits_for_two_landings_and_a_small_delay_is_left_to_the_tree(ctx, airport):
    """In trail on one radial 500 m apart: the second needs most of a landing
    gap, the third the gap after the second's slot as well (the chain of
    slots, worked out alike by everyone); one that needs less than half a
    360 flies none (the tree's landing gap extends or slows for it)."""
    a, b, c = (arrival(airport, ident, 200, r) for ident, r in (("A1", 8000), ("A2", 8500), ("A3", 9000)))
    gap = ctx.params.landing_gap_s
    seq = Sequencer(ctx.params.sequencing, ctx, "A3", 1)
    second = Sequencer(ctx.params.sequencing, ctx, "A2", 1).delay_needed(Scene(0.0, b, (a, c)))
    third = seq.delay_needed(Scene(0.0, c, (a, b)))
    assert second[1] == "A1" and third[1] == "A2"
    assert 0 < second[0] < gap < third[0] < 2 * gap
    assert third[0] == pytest.approx(second[0] + gap - (seq.eta(c) - seq.eta(b)), abs=1e-6)
    # far enough behind: a small delay, no 360
    late = arrival(airport, "A4", 200, 8000 + 600 * 5)
    s4 = Sequencer(ctx.params.sequencing, ctx, "A4", 1)
    need = s4.delay_needed(Scene(0.0, late, (a,)))
    assert need is not None and 0 < need[0] < 0.5 * s4.orbit_time(Scene(0.0, late, (a,)))
    assert s4.check(Scene(0.0, late, (a,))) is None


def _on_the_runway(airport, ident, height_m, past_threshold_m=300.0, speed=25.0):
    """An aircraft past the threshold of 26 on its heading (a receiver takes one
    rolling out at 25 m/s for airborne: only slower ones count as on the ground)."""
    rw = airport.runway("26")
    e, n = np.asarray(rw.threshold) + past_threshold_m * np.asarray(rw.along)
    return Agent(ident, AircraftState(0.0, float(e), float(n), airport.field_elevation + height_m,
                                      rw.heading, speed), "26", airborne=True)


def test_an_aircraft_rolling_out_has_landed_for_the_sequence_and_one_going_round_arrives_again(ctx, airport):
    """Seen on its arrival, then past the threshold low: out of the order, not a
    new arrival from the runway (a phantom the one behind would wait for). Past
    the threshold and climbing through the guard's floor: it went round, a new
    arrival on a new pattern."""
    lander = arrival(airport, "T1", 200, 8000)
    behind = arrival(airport, "A2", 235, 8400)
    s = Sequencer(ctx.params.sequencing, ctx, "A2", 1)
    assert s.delay_needed(Scene(0.0, behind, (lander,)))[1] == "T1"
    path = s._paths["T1"]                    # followed along its published pattern to the threshold
    final = int(np.flatnonzero(path.leg == path.leg_names.index("rollout"))[0])
    for k in range(0, final, 10):
        e, n, z = path.points[k]
        s.eta(Agent("T1", lander.state.__class__(0.0, float(e), float(n), float(z), float(path.track[k]),
                                                 lander.state.airspeed), "26"))
    rolling = _on_the_runway(airport, "T1", 1.0)
    assert s.eta(rolling) is None
    assert s.delay_needed(Scene(0.0, behind, (rolling,))) is None
    assert s.check(Scene(0.0, behind, (rolling,))) is None                 # no 360 for it
    climbing = _on_the_runway(airport, "T1", 2 * ctx.params.guard.ignore_below_m, speed=38.0)
    eta = s.eta(climbing)
    assert eta is not None and eta > 120.0                                  # round the pattern again


def test_the_sequence_counts_every_aircraft_known_not_only_the_planners_nearest(ctx, airport):
    """The companion's scene holds its nearest few tracks; the order of arrival
    is kept with every aircraft heard (the pilot passes them as `everyone`)."""
    rw = airport.runway("26")
    pilot = PlannerPilot("A2", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead, 1.0,
                         Landing(airport, rw, ApproachProfile.load()))
    ahead = arrival(airport, "T1", 200, 8000)
    behind = arrival(airport, "A2", 235, 8400)
    assert pilot.sequencer.check(Scene(0.0, behind, ()), [ahead]).startswith(ORBIT_EVENT)
    pilot.sequencer.end_orbit()
    ctx.forget("A2")
    alone = PlannerPilot("A2", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead, 1.0,
                         Landing(airport, rw, ApproachProfile.load()))
    alone.step(0.0, behind.state, lambda: Scene(0.0, behind, ()))
    assert not any(w.startswith(ORBIT_EVENT) for _, w in alone.events)    # the scene alone: nobody ahead
    ctx.forget("A2")
    told = PlannerPilot("A2", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead, 1.0,
                        Landing(airport, rw, ApproachProfile.load()))
    told.step(0.0, behind.state, lambda: Scene(0.0, behind, ()), lambda: [ahead])
    assert any(w.startswith(ORBIT_EVENT) and "behind T1" in w for _, w in told.events)


def test_a_resume_ends_the_360_under_way_and_says_so(ctx, airport):
    """After a pause (a reboot begins the vehicle clock again) a 360 timed on
    the old clock would never end: the resume ends it, as an event a replay
    follows, and the path it interrupted is flown again."""
    rw = airport.runway("26")
    pilot = PlannerPilot("A2", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead, 1.0,
                         Landing(airport, rw, ApproachProfile.load()))
    ahead = arrival(airport, "A1", 200, 8000, t=400.0)
    behind = arrival(airport, "A2", 235, 8400, t=400.0)
    pilot.step(400.0, behind.state, lambda: Scene(400.0, behind, (ahead,)))
    assert pilot.sequencer.orbit is not None and pilot.sequencer.orbit.ends_at > 400.0
    pilot.resume(2.0)
    assert pilot.sequencer.orbit is None and pilot.events[-1] == (2.0, ORBIT_DONE)
    assert ctx.reference_path(behind).leg_at(ctx.progress(behind, keep=False)) != ORBIT_LEG
    pilot.resume(3.0)                                                       # nothing under way: nothing said
    assert pilot.events[-1] == (2.0, ORBIT_DONE)


def test_no_360_low(ctx, airport):
    """A new pattern just after a go-around begins low: no 360 there (one at
    120 ft AGL and 30 degrees of bank flew into the ground on seed 91); the
    same arrival at its arrival height flies it."""
    ahead = arrival(airport, "A1", 200, 8000)
    behind = arrival(airport, "A2", 235, 8400)
    s = Sequencer(ctx.params.sequencing, ctx, "A2", 1)
    low = Agent("A2", behind.state.__class__(0.0, behind.state.east, behind.state.north,
                                             airport.field_elevation + units.ft_to_m(150), behind.state.heading,
                                             behind.state.airspeed), "26")
    assert s.delay_needed(Scene(0.0, low, (ahead,))) is not None
    assert s.check(Scene(0.0, low, (ahead,))) is None
    assert s.check(Scene(0.0, behind, (ahead,))).startswith(ORBIT_EVENT)


def test_after_a_climb_out_the_sequence_is_judged_along_the_circuit(ctx, airport):
    """A climb-out ending 800 m past the departure end with an arrival ahead:
    planned as a new pattern from there (a crossover of the field) the
    sequence asked a 360, which the circuit then replaced; judged along the
    circuit (its upwind leg is no arrival leg) it asks none, and the
    aircraft flies the circuit."""
    rw = airport.runway("26")
    approach = ApproachProfile.load()
    e, n = rw.from_runway(rw.length + 800.0, 0.0)
    up = AircraftState(0.0, float(e), float(n), airport.field_elevation + approach.go_around_height, rw.heading,
                       approach.go_around_speed)
    ego = Agent("A2", up, "26")
    ahead = arrival(airport, "A1", 200, 3000)
    scene = Scene(0.0, ego, (ahead,))
    # the new pattern from there would have had its 360
    assert Sequencer(ctx.params.sequencing, PlanningContext(ctx.params, airport, ctx.rules, ctx.costmap), "A2",
                     rw.pattern_side).check(scene).startswith(ORBIT_EVENT)
    pilot = PlannerPilot("A2", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead, 1.0,
                         Landing(airport, rw, approach))
    pilot.go_around(0.0, "a test")
    pilot.step(0.0, up, lambda: scene)                     # at the go-around height: the climb-out is done
    step = pilot.step(0.0, up, lambda: scene)
    assert step.decision is not None
    assert not any(w.startswith(ORBIT_EVENT) for _, w in pilot.events), pilot.events
    assert ctx.reference_path(ego).leg_at(ctx.progress(ego, keep=False)) == "upwind"
