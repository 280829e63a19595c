"""The guard between decisions: the conflict probe, conformance, the
event-triggered re-plan and the escape manoeuvre."""
import math
from dataclasses import replace

import numpy as np
import pytest

from companion import units
from companion.autonomy.guard import SeparationGuard
from companion.autonomy.pilot import PlannerPilot
from companion.sorts import load_planner_params, make_planner, GuardParams
from companion.types import Agent, AircraftState, Scene

EAST, WEST, NORTH = math.pi / 2, 3 * math.pi / 2, 0.0
ALT = 600.0          # m MSL, well above KBTP's field


def state(e, n, heading, speed=50.0, alt=ALT, t=0.0, turn_rate=0.0):
    return AircraftState(t, e, n, alt, heading, speed, 0.0, turn_rate)


def agent(ident, s, airborne=True):
    return Agent(ident, s, "26", airborne=airborne)


@pytest.fixture
def guard(params, airport):
    return SeparationGuard(params.guard, params.separation, params.primitives, airport.field_elevation)


def straight(params, speed=50.0):
    return params.primitives.nearest(speed, 0.0, 0.0)


def test_a_head_on_intruder_is_a_conflict_with_its_time(guard, params):
    own = state(0, 0, EAST)
    other = agent("T1", state(3000, 0, WEST))
    c = guard.first_conflict(own, straight(params), [other], (0.0, 0.0))
    assert c is not None and c.who == "T1"
    speed = params.primitives.airspeed[straight(params)]
    assert abs(c.in_s - (3000 - 300) / (speed + 50.0)) <= 1.5
    assert c.distance_m == pytest.approx(3000, abs=1)


def test_parallel_traffic_a_kilometre_away_is_clear(guard, params):
    own = state(0, 0, EAST)
    other = agent("T1", state(0, 1000, EAST))
    assert guard.first_conflict(own, straight(params), [other], (0.0, 0.0)) is None


def test_aircraft_on_the_runway_or_not_airborne_are_ignored(guard, params, airport):
    own = state(0, 0, EAST)
    low = agent("T1", state(1500, 0, WEST, alt=airport.field_elevation + 5))
    rolling = agent("T2", state(1500, 0, WEST), airborne=False)
    assert guard.first_conflict(own, straight(params), [low, rolling], (0.0, 0.0)) is None


def test_a_conflict_the_plan_foresaw_waits_one_it_did_not_alarms(guard, params):
    own = state(0, 0, EAST)
    far = agent("T1", state(4000, 0, WEST))          # loss in about 36 s: beyond act_within_s
    guard.planned(0.0, own, straight(params), [far], (0.0, 0.0))
    assert guard.check(0.0, own, [far], (0.0, 0.0)) is None, "foreseen by the plan"
    newcomer = agent("T2", state(4000, 50, WEST))    # as far, head-on: not in the plan
    alarm = guard.check(0.0, own, [newcomer], (0.0, 0.0))
    assert alarm is not None and "T2 off the plan" in alarm.why


def test_a_loss_predicted_soon_alarms_even_when_foreseen(guard, params):
    own = state(0, 0, EAST)
    near = agent("T1", state(2000, 0, WEST))         # about 17 s
    guard.planned(0.0, own, straight(params), [near], (0.0, 0.0))
    alarm = guard.check(0.0, own, [near], (0.0, 0.0))
    assert alarm is not None and "lost in" in alarm.why and alarm.conflict.in_s <= params.guard.act_within_s


def test_the_ownship_off_its_primitive_alarms_a_foreseen_conflict(guard, params):
    own = state(0, 0, EAST)
    far = agent("T1", state(4000, 0, WEST))
    guard.planned(0.0, own, straight(params), [far], (0.0, 0.0))
    drifted = state(250, 200, EAST, t=5.0)           # 200 m north of where the primitive has it
    moved = agent("T1", state(3750, 200, WEST, t=5.0))
    assert guard.deviation(5.0, drifted) > params.guard.own_deviation_m
    alarm = guard.check(5.0, drifted, [moved], (0.0, 0.0))
    assert alarm is not None and "off the primitive" in alarm.why


def test_the_escape_keeps_more_separation_than_flying_on(guard, params, airport):
    own = state(0, 0, EAST)
    others = [agent("T1", state(1500, 0, WEST))]
    action, clear = guard.escape(own, others, (0.0, 0.0), airport.field_elevation + 30)
    ahead = guard.tracks(own, (0.0, 0.0))[straight(params)]
    flying_on = np.hypot(ahead[:, 0] - (1500 - 50 * guard.times), ahead[:, 1]).min()
    assert clear > flying_on + 100
    assert params.primitives.flyable[action]
    assert abs(params.primitives.bank[action]) > 0, "it turns away"


def test_the_guard_reads_its_rules_and_refuses_bad_ones(tmp_path):
    from companion.config import ConfigError
    from companion.sorts import DEFAULT_SORTS_PARAMS
    text = DEFAULT_SORTS_PARAMS.read_text()
    p = load_planner_params()
    assert p.guard.enabled and p.guard.horizon_s == 40 and p.guard.act_within_s == 25
    bad = tmp_path / "sorts.toml"
    bad.write_text(text.replace("act_within_s = 25", "act_within_s = 90"))
    with pytest.raises(ConfigError, match="act_within_s"):
        load_planner_params(bad)
    bad.write_text(text.replace("horizon_s = 40", "horizon_s = 40\nhorizn = 3"))
    with pytest.raises(ConfigError, match="horizn"):
        load_planner_params(bad)


# -- in the pilot ------------------------------------------------------------------------

def _pilot(ctx, airport, rules, own):
    ctx.set_reference_path("OWN", airport.pattern_path("26", own, rules))
    return PlannerPilot("OWN", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead)


def _scene(t, own, others):
    return Scene(t, Agent("OWN", own, "26"), tuple(others))


def _arrival(airport, t=0.0):
    e, n = 5000 * math.sin(math.radians(70)), 5000 * math.cos(math.radians(70))
    return AircraftState(t, e, n, airport.field_elevation + units.ft_to_m(1500), math.radians(250),
                         units.kt_to_mps(90))


def test_an_intruder_mid_primitive_re_plans_at_once_and_restarts_the_schedule(ctx, airport, rules):
    own = _arrival(airport)
    pilot = _pilot(ctx, airport, rules, own)
    step = pilot.step(0.0, own, lambda: _scene(0.0, own, []))
    assert step.decision is not None and pilot.replans == 0
    for t in range(1, 6):
        assert pilot.step(float(t), own, lambda t=t: _scene(float(t), own, [])).decision is None
    # out of nowhere (a target ADS-B just heard), 3 km ahead and head-on, 30 s from a loss
    ahead = own.heading
    e, n = own.east + 3000 * math.sin(ahead), own.north + 3000 * math.cos(ahead)
    intruder = Agent("T9", AircraftState(6.0, e, n, own.alt, (ahead + math.pi) % (2 * math.pi), 45.0), "26")
    own6 = replace(own, t=6.0)
    step = pilot.step(6.0, own6, lambda: _scene(6.0, own6, [intruder]))
    assert step.decision is not None and pilot.replans == 1
    assert step.decision.info["trigger"].startswith("T9 off the plan")
    assert pilot.next_decision == pytest.approx(26.0), "the 20-s schedule starts again from the re-plan"
    assert any(what.startswith("re-plan:") for _, what in pilot.events)
    # the same alarm does not re-plan again before replan_interval_s
    own7 = replace(own, t=7.0)
    assert pilot.step(7.0, own7, lambda: _scene(7.0, own7, [intruder])).decision is None


class FlyOn:
    """A planner that always flies straight on, whatever is ahead."""
    name = "fly-on"
    guarded = True
    decision_interval_s = None

    def __init__(self, ctx):
        self.ctx = ctx

    def decide(self, scene, budget_s=None):
        from companion.sorts import Decision
        return Decision(self.ctx.primitives.nearest(scene.ego.state.airspeed, 0.0, 0.0), 0.001)


def test_a_loss_the_new_plan_does_not_avoid_soon_is_an_escape(ctx, airport, rules):
    own = _arrival(airport)
    ctx.set_reference_path("OWN", airport.pattern_path("26", own, rules))
    pilot = PlannerPilot("OWN", FlyOn(ctx), ctx.primitives, ctx.params.executor_lead)
    pilot.step(0.0, own, lambda: _scene(0.0, own, []))
    ahead = own.heading
    e, n = own.east + 1500 * math.sin(ahead), own.north + 1500 * math.cos(ahead)
    intruder = Agent("T9", AircraftState(1.0, e, n, own.alt, (ahead + math.pi) % (2 * math.pi), 45.0), "26")
    own1 = replace(own, t=1.0)
    step = pilot.step(1.0, own1, lambda: _scene(1.0, own1, [intruder]))
    d = step.decision
    assert d is not None and pilot.replans == 1 and pilot.escapes == 1
    assert d.info["escape"] and d.info["planned_action"] != d.action
    assert any(what.startswith("escape:") for _, what in pilot.events)
    g = pilot.guard
    tracks = g.tracks(own1, (0.0, 0.0))
    other = np.asarray(intruder.state.position)[None, :] + g.times[:, None] * intruder.state.ground_velocity()[None, :]

    def worst(a):
        return np.hypot(tracks[a, :, 0] - other[:, 0], tracks[a, :, 1] - other[:, 1]).min()
    assert worst(d.action) > worst(d.info["planned_action"]) + 200
    assert pilot.executor.action == d.action, "the escape is what is flown"


def test_a_disabled_guard_watches_nothing(ctx, airport, rules):
    from dataclasses import replace as rep
    ctx.params = rep(ctx.params, guard=GuardParams(enabled=False))
    own = _arrival(airport)
    pilot = _pilot(ctx, airport, rules, own)
    assert pilot.guard is None
    pilot.step(0.0, own, lambda: _scene(0.0, own, []))
    ahead = own.heading
    e, n = own.east + 1500 * math.sin(ahead), own.north + 1500 * math.cos(ahead)
    intruder = Agent("T9", AircraftState(1.0, e, n, own.alt, (ahead + math.pi) % (2 * math.pi), 45.0), "26")
    own1 = replace(own, t=1.0)
    assert pilot.step(1.0, own1, lambda: _scene(1.0, own1, [intruder])).decision is None, "nothing between decisions"
    assert pilot.replans == 0 and pilot.escapes == 0


def test_a_neighbour_turning_toward_the_ownship_is_seen_before_a_straight_line_would(guard, params):
    own = state(0, 0, EAST)
    parallel = state(1000, 1000, EAST)                       # 1 km north, the same way: clear if straight
    assert guard.first_conflict(own, straight(params), [agent("T1", parallel)], (0.0, 0.0)) is None
    turning = replace(parallel, turn_rate=math.radians(3.0))  # a standard-rate right turn, across our track
    c = guard.first_conflict(own, straight(params), [agent("T1", turning)], (0.0, 0.0))
    assert c is not None and c.who == "T1" and 25 <= c.in_s <= 40


def test_the_guard_watches_a_climb_out_and_escapes_traffic_on_its_heading(ctx, airport, params):
    """Two aircraft going around at once fly the same runway heading: the one
    climbing out sees the other ahead and leaves the climb-out for an escape,
    then plans a new pattern; with the way clear it climbs out undisturbed."""
    from companion.aircraft import ApproachProfile
    from companion.autonomy.pilot import NEW_PATTERN, Landing
    rw = airport.runway("26")
    approach = ApproachProfile.load()
    e, n = rw.from_runway(500.0, 0.0)
    own = AircraftState(0.0, float(e), float(n), airport.field_elevation + 60.0, rw.heading, 38.0)
    e2, n2 = rw.from_runway(1700.0, 0.0)
    ahead = AircraftState(0.0, float(e2), float(n2), airport.field_elevation + 70.0,
                          (rw.heading + math.pi) % (2 * math.pi), 40.0)

    def pilot_climbing_out():
        p = PlannerPilot("OWN", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead,
                         1.0, Landing(airport, rw, approach))
        p.go_around(0.0, "runway occupied")
        return p
    clear = pilot_climbing_out()
    step = clear.step(0.0, own, lambda: Scene(0.0, Agent("OWN", own, "26"), ()))
    assert clear.climbing_out and step.targets.heading == pytest.approx(rw.heading)
    busy = pilot_climbing_out()
    step = busy.step(0.0, own, lambda: Scene(0.0, Agent("OWN", own, "26"), (Agent("T", ahead, "08"),)))
    assert busy.climbing_out and busy.escapes == 1           # the go-around goes on after the escape
    whats = [w for _, w in busy.events]
    assert any(w.startswith("escape:") and "climbing out: separation from T" in w for w in whats)
    assert NEW_PATTERN not in whats
    assert abs(math.remainder(step.targets.heading - rw.heading, 2 * math.pi)) > math.radians(5)
    # low (60 m), the escape climbs at least as the climb-out did: one flown level at 120 ft, then
    # turned at 30 degrees there, flew into the ground on seed 91
    climb_out = ctx.primitives.nearest(approach.go_around_speed, 0.0, approach.go_around_climb)
    assert busy.executor.action is not None
    assert ctx.primitives.climb_rate[busy.executor.action] >= ctx.primitives.climb_rate[climb_out] - 1e-9 > 0
    # still low over the runway, the escape is flown to its end: not a new escape every second
    escape_end = busy.executor.targets(20.0)
    for t in range(1, 20):
        later = replace(own, t=float(t))
        scene = Scene(float(t), Agent("OWN", later, "26"), (Agent("T", ahead, "08"),))
        flown = busy.step(float(t), later, lambda scene=scene: scene)
        assert busy.escapes == 1 and busy.go_arounds == 1, t
        assert flown.targets == busy.executor.targets(float(t)), t
    # after it, still low: the same go-around climbs on, the way the escape ended (planned from
    # 203 ft AGL, a new pattern descended into the ground: seed 21, MAVLink world, episode 12)
    later = replace(own, t=20.0, heading=escape_end.heading)
    flown = busy.step(20.0, later, lambda: Scene(20.0, Agent("OWN", later, "26"), ()))
    assert busy.climbing_out and busy.go_arounds == 1 and busy.escapes == 1
    assert flown.targets.heading == pytest.approx(escape_end.heading)
    assert flown.targets.altitude == pytest.approx(airport.field_elevation + approach.go_around_height)
    assert flown.targets.climb_rate > 0
    # at the go-around height the climb-out is over: a new pattern from where it is (not the circuit)
    high = replace(later, t=21.0, alt=airport.field_elevation + approach.go_around_height)
    busy.step(21.0, high, lambda: Scene(21.0, Agent("OWN", high, "26"), ()))
    assert not busy.climbing_out and busy.events[-1][1] == NEW_PATTERN and busy.decision_due(21.0)


def _gone_round_with_traffic_ahead(ctx, airport, own_at, ahead_at):
    """A planner's pilot gone round on runway 26 at `own_at` (m along the
    runway from its threshold, m AGL, m/s), traffic head-on on the runway
    heading at `ahead_at` (m along, m AGL), after its first step."""
    from companion.aircraft import ApproachProfile
    from companion.autonomy.pilot import Landing
    rw = airport.runway("26")
    (u, h, v), (u2, h2) = own_at, ahead_at
    e, n = rw.from_runway(u, 0.0)
    own = AircraftState(0.0, float(e), float(n), airport.field_elevation + h, rw.heading, v)
    e2, n2 = rw.from_runway(u2, 0.0)
    ahead = Agent("T", AircraftState(0.0, float(e2), float(n2), airport.field_elevation + h2,
                                     (rw.heading + math.pi) % (2 * math.pi), 40.0), "08")
    p = PlannerPilot("OWN", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead,
                     1.0, Landing(airport, rw, ApproachProfile.load()))
    p.go_around(0.0, "runway occupied")
    p.step(0.0, own, lambda: Scene(0.0, Agent("OWN", own, "26"), (ahead,)))
    return p, own, ahead


def test_an_escape_from_a_climb_out_that_runs_into_new_traffic_escapes_again(ctx, airport):
    """The escape is watched too: traffic that appears head-on on its track
    is a second escape, not before `replan_interval_s` after the first (no
    new escape every second), and the go-around still climbs on after it."""
    p, own, ahead = _gone_round_with_traffic_ahead(ctx, airport, (500.0, 60.0, 38.0), (1700.0, 70.0))
    assert p.escapes == 1 and p.climbing_out
    track = p.guard.tracks(own, (0.0, 0.0))[p.executor.action]       # the escape, 1 Hz
    d = track[17, :2] - track[15, :2]
    towards = math.atan2(-d[0], -d[1]) % (2 * math.pi)
    new = Agent("N", AircraftState(0.0, float(track[16, 0]), float(track[16, 1]), float(track[16, 2]),
                                   towards, 40.0), "26")
    interval = ctx.params.guard.replan_interval_s
    for t in range(1, 12):
        later = replace(own, t=float(t))
        scene = Scene(float(t), Agent("OWN", later, "26"), (ahead, replace(new, state=replace(new.state, t=float(t)))))
        p.step(float(t), later, lambda scene=scene: scene)
        assert p.escapes == (1 if t < interval else 2), t
    assert p.climbing_out and p.go_arounds == 1
    assert any("separation from N" in w for _, w in p.events), p.events


def _head_on(ctx, airport, rules, escalate_within_s, gaps):
    """A planner that flies straight on, and traffic T9 head-on at 45 m/s:
    at each (t, gap) it is gap metres ahead of the ownship. The pilot, after."""
    own = _arrival(airport)
    ahead = own.heading
    back = (ahead + math.pi) % (2 * math.pi)
    ctx.params = replace(ctx.params, guard=replace(ctx.params.guard, escalate_within_s=escalate_within_s))
    ctx.set_reference_path("OWN", airport.pattern_path("26", own, rules))
    pilot = PlannerPilot("OWN", FlyOn(ctx), ctx.primitives, ctx.params.executor_lead)
    pilot.step(0.0, own, lambda: _scene(0.0, own, []))
    for t, gap in gaps:
        me = replace(own, t=t, east=own.east + (t - 1) * own.airspeed * math.sin(ahead),
                     north=own.north + (t - 1) * own.airspeed * math.cos(ahead))
        it = Agent("T9", AircraftState(t, me.east + gap * math.sin(ahead), me.north + gap * math.cos(ahead),
                                       own.alt, back, 45.0), "26")
        pilot.step(t, me, lambda t=t, me=me, it=it: _scene(t, me, [it]))
    return pilot


def test_a_second_re_plan_that_still_loses_the_same_neighbour_escalates_to_an_escape(ctx, airport, rules):
    """Head-on at 3 km, a planner that flies straight on: the first re-plan
    (32 s out) leaves the conflict; ten seconds later the second still
    loses it in 21 s. Without escalation the escape waits for 15 s; with
    `escalate_within_s = 25` the second re-plan escapes."""
    closing = _arrival(airport).airspeed + 45.0
    gaps = [(t, 3000.0 - (t - 1) * closing) for t in (1.0, 11.0)]     # the two aircraft as they close
    plain, escalating = _head_on(ctx, airport, rules, 0.0, gaps), _head_on(ctx, airport, rules, 25.0, gaps)
    assert plain.replans == 2 and plain.escapes == 0
    assert escalating.replans == 2 and escalating.escapes == 1
    assert any("second plan in a row" in w for _, w in escalating.events)


def test_with_escalation_off_an_escape_is_never_called_a_second_plan_in_a_row(ctx, airport, rules):
    """Escalation off (`escalate_within_s = 0`): a re-plan that leaves a
    head-on conflict 20 s away, then the same neighbour already inside the
    separation volume at the next re-plan (0 s). That escape is the plain
    one ("on the plan"); a loss 0 s away once counted as escalation."""
    pilot = _head_on(ctx, airport, rules, 0.0, [(1.0, 2100.0), (11.0, 200.0)])
    assert pilot.replans == 2 and pilot.escapes == 1, pilot.events
    escapes = [w for _, w in pilot.events if w.startswith("escape")]
    assert len(escapes) == 1 and "lost in 0 s on the plan" in escapes[0], escapes


def test_after_the_vehicle_rebooted_the_guard_watches_on_the_new_clock(ctx, airport, rules):
    """A re-plan at vehicle second 500, then the autopilot reboots and its
    clock begins again: the guard must not wait for second 510 of the old
    clock before it may re-plan again."""
    own = _arrival(airport, t=494.0)
    pilot = _pilot(ctx, airport, rules, own)
    assert pilot.step(494.0, own, lambda: _scene(494.0, own, [])).decision is not None
    ahead = own.heading

    def head_on(t, o):
        e, n = o.east + 3000 * math.sin(ahead), o.north + 3000 * math.cos(ahead)
        return Agent("T9", AircraftState(t, e, n, o.alt, (ahead + math.pi) % (2 * math.pi), 45.0), "26")
    own500 = replace(own, t=500.0)
    assert pilot.step(500.0, own500, lambda: _scene(500.0, own500, [head_on(500.0, own500)])).decision is not None
    assert pilot.replans == 1
    pilot.resume(3.0)                          # the clock began again
    own3 = replace(own, t=3.0)
    assert pilot.step(3.0, own3, lambda: _scene(3.0, own3, [])).decision is not None   # decided afresh
    own9 = replace(own, t=9.0)
    assert pilot.step(9.0, own9, lambda: _scene(9.0, own9, [head_on(9.0, own9)])).decision is not None
    assert pilot.replans == 2


def test_no_handover_while_the_escape_from_a_climb_out_is_flown(ctx, airport):
    """Gone round on a short final, escaping traffic on the runway heading,
    still low in the final funnel: no new handover until the escape is flown
    (handed over again at once, the occupied runway sent it round again, five
    times in 13 s on seed 91, and it ended in the ground)."""
    p, own, ahead = _gone_round_with_traffic_ahead(ctx, airport, (-1000.0, 45.0, 36.0), (1200.0, 60.0))
    assert p.escapes == 1
    for t in range(1, 19):
        later = replace(own, t=float(t))
        step = p.step(float(t), later, lambda later=later, t=t: Scene(float(t), Agent("OWN", later, "26"), (ahead,)))
        assert not step.hand_over and not p.handed_over, t


def test_one_primitives_track_is_its_row_of_the_whole_sets(params, airport):
    """The check every second rolls out only the primitive flown: with the
    aircraft's lags, from states off the tree's cache, each row is the
    whole set's, value for value (the decisions and escapes read the set)."""
    from companion.aircraft import Performance
    prims = params.primitives.for_aircraft(Performance.load())
    assert prims.response is not None
    rng = np.random.default_rng(7)
    for _ in range(40):
        own = AircraftState(0.0, *rng.uniform(-8000, 8000, 2), rng.uniform(300, 1200), rng.uniform(0, 2 * math.pi),
                            rng.uniform(30, 60), rng.uniform(-4, 4), rng.uniform(-0.2, 0.2))
        wind = tuple(rng.uniform(-8, 8, 2))
        whole = SeparationGuard(params.guard, params.separation, prims, airport.field_elevation).tracks(own, wind)
        alone = SeparationGuard(params.guard, params.separation, prims, airport.field_elevation)
        for k in rng.choice(prims.size, 6, replace=False):
            assert np.array_equal(alone.track(own, int(k), wind), whole[k])
