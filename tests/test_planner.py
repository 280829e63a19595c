"""The planners on built situations."""
import math

import numpy as np
import pytest

from companion import units
from companion.airspace.arrivals import ring_arrival
from companion.sorts import make_planner
from companion.rules.separation import min_horizontal_distance, violates
from companion.types import Agent, AircraftState, Scene
from companion.autonomy.pilot import PlannerPilot
from sitl.traffic.controllers import PlannedFlight
from sitl.vehicle.kinematic import KinematicAircraft
from sitl.world import World


def on_final(airport, runway, distance_m, height_ft, speed_kt=80, t=0.0):
    """An aircraft on the extended centreline, `distance_m` before the threshold."""
    e, n = runway.from_runway(-distance_m, 0.0)
    return AircraftState(t, float(e), float(n), airport.field_elevation + units.ft_to_m(height_ft),
                         runway.heading, units.kt_to_mps(speed_kt))


def test_empty_sky_follows_the_reference_and_lands(ctx, airport, rules, params):
    rw = airport.runway("26")
    start = ring_arrival(airport, math.radians(200), 10000, units.ft_to_m(1500), rules.enroute_speed)
    path = airport.pattern_path(rw, start, rules)
    ctx.set_reference_path("A1", path)
    ctrl = PlannedFlight(PlannerPilot("A1", make_planner("sorts", ctx), params.primitives, params.executor_lead))
    world = World()
    ac = world.add("A1", KinematicAircraft(start), ctrl, "26")
    track = [start.position]
    landed = False
    while world.time < 1200 and not landed:
        before = ac.state.position
        world.step()
        track.append(ac.state.position)
        landed = rw.gate_crossing(np.stack([before, ac.state.position])[None], rules.gate,
                                  airport.field_elevation)[0] > 0
    assert landed, "a lone aircraft should land"
    err = path.distance_to(np.array(track))
    assert err.mean() < 150.0, f"mean distance to the reference {err.mean():.0f} m"
    assert np.percentile(err, 95) < 400.0


def test_head_on_on_final_turns_away(ctx, airport, params):
    rw = airport.runway("26")
    ego = on_final(airport, rw, 5000, 900)
    # opposite direction on the same centreline, same height, 1.7 km ahead
    e, n = rw.from_runway(-3300, 0.0)
    intruder = AircraftState(0.0, float(e), float(n), ego.alt, (rw.heading + math.pi) % (2 * math.pi),
                             units.kt_to_mps(100))
    scene = Scene(0.0, Agent("ego", ego, "26"), (Agent("intruder", intruder, "26"),))
    p = params.primitives
    straight = p.nearest(ego.airspeed, 0.0, 0.0)
    pos, _ = p.rollout(ego.east, ego.north, ego.alt, ego.heading)
    intruder_track = p.rollout_motion(intruder)
    assert violates(pos[0, straight], intruder_track, params.separation), "the situation must be a conflict"
    d = make_planner("sorts", ctx).decide(scene)
    assert not violates(pos[0, d.action], intruder_track, params.separation)
    assert min_horizontal_distance(pos[0, d.action], intruder_track) > params.separation.horizontal
    assert abs(p.bank[d.action]) > 0, "separating means turning off the centreline"


def test_goal_in_reach_is_taken(ctx, airport, rules, params):
    rw = airport.runway("08")
    ego = on_final(airport, rw, 700, 150, speed_kt=80)
    d = make_planner("sorts", ctx).decide(Scene(0.0, Agent("ego", ego, "08"), ()))
    pos, _ = params.primitives.rollout(ego.east, ego.north, ego.alt, ego.heading)
    assert rw.gate_crossing(pos[0, d.action][None], rules.gate, airport.field_elevation)[0] > 0
    assert d.value == pytest.approx(1.0)


def test_partner_is_the_soonest_conflict_not_the_nearest(ctx, airport):
    ego = AircraftState(0, 0, 0, 700, 0.0, 50)                       # north-bound
    near_diverging = AircraftState(0, 800, -200, 700, math.radians(120), 50)
    converging = AircraftState(0, 2500, 2500, 700, math.radians(270), 50)
    scene = Scene(0, Agent("e", ego, "26"), (Agent("n", near_diverging, "26"), Agent("c", converging, "26")))
    planner = make_planner("sorts", ctx)
    assert scene.agents[planner.choose_partner(scene)].id == "c"


def test_ablation_blends_reference_and_social(ctx, airport, params):
    rw = airport.runway("26")
    ego = on_final(airport, rw, 4000, 700)
    scene = Scene(0.0, Agent("ego", ego, "26"), ())
    d = make_planner("ablation", ctx).decide(scene)
    assert 0 <= d.action < params.primitives.size and d.simulations == 0
    # on a stabilised final both terms agree: about straight ahead
    assert abs(params.primitives.bank[d.action]) <= math.radians(7)


def test_wall_time_budget_is_anytime(ctx, airport):
    rw = airport.runway("26")
    scene = Scene(0.0, Agent("ego", on_final(airport, rw, 6000, 1000), "26"), ())
    planner = make_planner("sorts", ctx)
    d = planner.decide(scene, budget_s=1e-9)
    assert d.simulations == 0 and 0 <= d.action < 252
    full = planner.decide(scene)
    assert full.simulations == ctx.params.mcts.simulations


def test_same_scene_same_decision(ctx, airport):
    rw = airport.runway("26")
    a = on_final(airport, rw, 6000, 1000)
    b = AircraftState(0.0, a.east + 1500, a.north - 900, a.alt, a.heading + 1.0, 45.0)
    scene = Scene(0.0, Agent("a", a, "26"), (Agent("b", b, "26"),))
    d1 = make_planner("sorts", ctx).decide(scene)
    d2 = make_planner("sorts", ctx).decide(scene)
    assert d1.action == d2.action and d1.value == d2.value


def test_nan_state_is_refused_never_planned():
    with pytest.raises(ValueError, match="'alt' is not a finite number"):
        AircraftState(0.0, 0.0, 0.0, float("nan"), 0.0, 50.0)
    with pytest.raises(ValueError, match="airspeed"):
        AircraftState(0.0, 0.0, 0.0, 500.0, 0.0, float("inf"))
    good = AircraftState(0.0, 0.0, 0.0, 500.0, 0.0, 50.0)
    with pytest.raises(ValueError, match="history holds non-finite"):
        Agent("x", good, "26", np.array([[0.0, float("nan"), 500.0]]))
    with pytest.raises(ValueError, match="wind_east"):
        Scene(0.0, Agent("x", good, "26"), (), (float("nan"), 0.0))


def test_unknown_goal_runway_is_refused(ctx):
    s = AircraftState(0.0, 0.0, 0.0, 700.0, 0.0, 50.0)
    with pytest.raises(ValueError, match="no runway '27'"):
        make_planner("sorts", ctx).decide(Scene(0.0, Agent("x", s, "27"), ()))


def test_unknown_planner_name(ctx):
    from companion.config import ConfigError
    with pytest.raises(ConfigError, match="unknown planner 'greedy'"):
        make_planner("greedy", ctx)


def test_an_aircraft_in_trail_is_the_partner(ctx):
    ego = AircraftState(0, 0, 0, 700, 0.0, 50)
    trail = AircraftState(0, 0, -250, 700, 0.0, 50)                  # same speed, 250 m behind
    converging = AircraftState(0, 2500, 2500, 700, math.radians(270), 50)
    scene = Scene(0, Agent("e", ego, "26"), (Agent("c", converging, "26"), Agent("t", trail, "26")))
    assert scene.agents[make_planner("sorts", ctx).choose_partner(scene)].id == "t"


def test_a_conflict_between_two_others_does_not_blind_a_bystander(ctx):
    """Two other aircraft 250 m apart and closing: their conflict is theirs.
    A bystander 2 km off still finds safe plans (the partner's moves are not
    all counted as losses for their clash with the background aircraft)."""
    ego = AircraftState(0, 0, 0, 700, 0.0, 50)                          # north-bound
    a = AircraftState(0, 2000, 2000, 700, math.radians(270), 50)        # west-bound, converging
    b = AircraftState(0, 1750, 2000, 700, math.radians(90), 50)         # head-on with a, 250 m
    scene = Scene(0, Agent("e", ego, "26"), (Agent("a", a, "26"), Agent("b", b, "26")))
    d = make_planner("sorts", ctx).decide(scene)
    # blind, every move it searched was a loss and it flew one it had not searched (value 0)
    searched = d.root.visits > 0
    safe = int((d.root.value[searched] > -1.0).sum())
    assert safe >= 5, f"bystander planned blind: {safe} of {int(searched.sum())} searched moves safe; {d.info}"
    assert d.info["visits"] >= 1 and d.value is not None and d.value > -1.0


def test_when_every_searched_move_loses_separation_the_least_bad_is_flown(ctx, params):
    """Head-on at 350 m: no move keeps 300 m. The decision is the move that
    keeps the most, not an arbitrary unsearched one."""
    ego = AircraftState(0, 0, 0, 700, 0.0, 50)
    intruder = AircraftState(0, 0, 350, 700, math.pi, 50)
    scene = Scene(0, Agent("e", ego, "26"), (Agent("i", intruder, "26"),))
    d = make_planner("sorts", ctx).decide(scene)
    p = params.primitives
    pos, _ = p.rollout(ego.east, ego.north, ego.alt, ego.heading)
    closest = min_horizontal_distance(pos[0], p.rollout_motion(intruder)[None])
    assert d.value == -1.0
    assert closest[d.action] >= closest.max() - 1.0, \
        f"flew {closest[d.action]:.0f} m of closest approach; {closest.max():.0f} m was possible"


@pytest.mark.parametrize("aircraft_aware", [False, True])
def test_low_off_the_final_with_nothing_above_the_floor_it_climbs(params, airport, rules, costmap, aircraft_aware):
    """80 ft AGL, 1.2 km short of runway 08 and 400 m beside its centreline,
    headed away from it: no primitive stays above the 100-ft floor, so
    separation and the reference cannot choose. A 30-degree turn down toward
    the runway from here flew into the ground (seed 21, MAVLink world, episode
    12); the least bad move is the one that stays highest."""
    from companion.aircraft import ApproachProfile, Performance
    from companion.sorts import PlanningContext
    p = params.for_aircraft(Performance.load(), ApproachProfile.load()) if aircraft_aware else params
    ctx = PlanningContext(p, airport, rules, costmap)
    rw = airport.runway("08")
    e, n = rw.from_runway(-1150.0, -400.0)
    ego = AircraftState(0.0, float(e), float(n), airport.field_elevation + units.ft_to_m(80),
                        math.radians(315), units.kt_to_mps(75), -2.0)
    far = AircraftState(0.0, -1850.0, 830.0, airport.field_elevation + 280.0, math.radians(265), 45.0)
    d = make_planner("sorts", ctx).decide(Scene(0.0, Agent("e", ego, "08"), (Agent("A1", far, "08"),)))
    prims = ctx.primitives
    pos, _ = prims.rollout_state(ego)
    assert not ctx.above_floor(pos, rw.gate_crossing(pos, ctx.rules.gate, airport.field_elevation)).any()
    lowest = np.where(prims.flyable, pos[:, 1:, 2].min(axis=1), -np.inf)
    assert lowest[d.action] >= lowest.max() - 5.0, (prims.describe(d.action), d.info)
    assert prims.climb_rate[d.action] > 0


def test_robust_first_move_keeps_separation_whatever_the_other_does(params, airport, rules, costmap):
    """`robust_first_move = true`, crossing at 1.4 km: where some first move
    keeps 300 m against every move the other aircraft could make in the same
    20 s, the planner flies one of those, not one that relies on guessing the
    other's choice."""
    from dataclasses import replace
    from companion.sorts import PlanningContext
    robust = replace(params, mcts=replace(params.mcts, robust_first_move=True))
    ctx = PlanningContext(robust, airport, rules, costmap)
    ego = AircraftState(0, 0, 0, 700, 0.0, 50)                           # north-bound
    other = AircraftState(0, 1000, 1000, 700, math.radians(225), 50)    # south-west-bound, 1.4 km
    scene = Scene(0, Agent("e", ego, "26"), (Agent("o", other, "26"),))
    p = params.primitives
    pos, _ = p.rollout(ego.east, ego.north, ego.alt, ego.heading)
    opos, _ = p.rollout(other.east, other.north, other.alt, other.heading)
    safe = ~violates(pos[0][:, None], opos[0][None], params.separation).any(axis=1)
    assert safe.any() and not safe.all(), "the situation must leave some, not all, moves robust"
    d = make_planner("sorts", ctx).decide(scene)
    assert safe[d.action], "flew a move some choice of the other aircraft would lose separation with"


@pytest.mark.parametrize("ahead", ["rolling out", "rolling out beside the centreline", "crossing the threshold"])
def test_no_landing_on_an_occupied_runway(ctx, airport, rules, params, ahead):
    """A goal in reach is not taken while the aircraft ahead is on the
    runway (or crosses its threshold seconds before): the planner flies on
    instead; with the rule off (landing_gap_s = 0) it lands. A landing the
    gate let cross 150 m off the centreline rolls out there, and occupies
    the runway all the same."""
    from dataclasses import replace as rep
    rw = airport.runway("08")
    ego = on_final(airport, rw, 600, 110, speed_kt=80)
    if ahead.startswith("rolling out"):
        e, n = rw.from_runway(400.0, 150.0 if "beside" in ahead else 0.0)
        other = Agent("lead", AircraftState(0.0, float(e), float(n), airport.field_elevation, rw.heading, 20.0),
                      "08", airborne=False)
    else:
        other = Agent("lead", on_final(airport, rw, 60, 15, speed_kt=60), "08")    # crosses in 2 s
    scene = Scene(0.0, Agent("ego", ego, "08"), (other,))
    pos, _ = params.primitives.rollout(ego.east, ego.north, ego.alt, ego.heading)

    def lands(d):
        return rw.gate_crossing(pos[0, d.action][None], rules.gate, airport.field_elevation)[0] > 0
    assert not lands(make_planner("sorts", ctx).decide(scene)), "runway occupied: no landing"
    ctx.params = rep(ctx.params, landing_gap_s=0.0)
    assert lands(make_planner("sorts", ctx).decide(scene)), "without the rule it lands"


def test_an_aircraft_ahead_below_the_floor_on_short_final_leaves_the_ego_its_moves(ctx, airport, rules):
    """The aircraft ahead, 200 m from the threshold at 40 ft, is below the
    planner's 100-ft floor, as every landing is on its last few hundred
    metres. As the ego's partner it must still have moves: were they all
    pruned by the floor, every ego move would look like a loss (value -1)
    and the ego behind it would fly an arbitrary one."""
    rw = airport.runway("08")
    ego = on_final(airport, rw, 1300, 230, speed_kt=80)
    lead = Agent("lead", on_final(airport, rw, 200, 40, speed_kt=65), "08")
    assert lead.state.alt < ctx.floor()
    d = make_planner("sorts", ctx).decide(Scene(0.0, Agent("ego", ego, "08"), (lead,)))
    assert d.info["partner"] == "lead"
    assert d.value is not None and d.value > 0, f"the ego saw no safe way on: value {d.value}"


def test_the_tree_keeps_clear_of_the_aircraft_outside_the_pair_unless_switched_off(ctx, airport):
    """background_check: a third aircraft head-on ahead (not the partner, which
    flies alongside) takes away the ego's moves that meet it; switched off, only
    the partner is kept clear of in the tree."""
    from dataclasses import replace as rep
    ego = AircraftState(0.0, 6000.0, 0.0, airport.field_elevation + 450.0, math.radians(270), 50.0)
    beside = AircraftState(0.0, 6000.0, 500.0, airport.field_elevation + 450.0, math.radians(270), 50.0)
    ahead = AircraftState(0.0, 4000.0, 0.0, airport.field_elevation + 450.0, math.radians(90), 50.0)
    scene = Scene(0.0, Agent("ego", ego, "26"), (Agent("beside", beside, "26"), Agent("ahead", ahead, "26")))
    on = make_planner("sorts", ctx).decide(scene)
    assert on.info["partner"] == "beside" and on.info["background"] == ["ahead"]
    ctx.params = rep(ctx.params, mcts=rep(ctx.params.mcts, background_check=False))
    off = make_planner("sorts", ctx).decide(scene)
    assert off.info["partner"] == "beside"
    assert on.info["valid_actions"] < off.info["valid_actions"]
