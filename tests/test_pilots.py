"""Rule-based pattern pilots in the kinematic world."""
import math
from dataclasses import replace

import numpy as np
import pytest

from companion import units
from companion.airspace.arrivals import ring_arrival
from companion.config import ConfigError, params_path
from companion.types import AircraftState
from sitl.traffic.controllers import RolloutController
from sitl.vehicle.kinematic import KinematicAircraft
from sitl.traffic.pilots import PatternPilot, PilotConfig, PilotStyle, Traffic
from sitl.world import World


@pytest.fixture(scope="module")
def pilots():
    return PilotConfig.load()


def fly(world, airport, rules, until, watch):
    """Step the world; a pilot crossing its gate starts rolling out. Returns
    the landing time of every aircraft that landed."""
    landed = {}
    while world.time < until and any(a.airborne for a in world.active()):
        before = {a.id: a.state.position for a in world.active()}
        world.step()
        for a in world.active():
            if not a.airborne:
                continue
            rw = airport.runway(a.goal)
            seg = np.stack([before[a.id], a.state.position])
            if rw.gate_crossing(seg[None], rules.gate, airport.field_elevation)[0]:
                landed[a.id] = world.time
                a.airborne = False
                a.controller = RolloutController(rw, airport.field_elevation, world.time, 30.0)
        watch(world)
    return landed


@pytest.mark.parametrize("bearing", [20, 110, 200, 290])
def test_a_lone_pilot_lands_from_any_bearing(airport, rules, pilots, bearing):
    rw = airport.runway("26")
    rng = np.random.default_rng(bearing)
    start = ring_arrival(airport, math.radians(bearing), 10000, units.ft_to_m(1500), rules.enroute_speed)
    pilot = PatternPilot("P1", airport, PilotStyle.draw(rng, rules, pilots), pilots, start, rw)
    world = World()
    world.add("P1", KinematicAircraft(start), pilot, "26")
    heights = []
    landed = fly(world, airport, rules, 1500, lambda w: heights.append(w.aircraft["P1"].state.alt))
    assert "P1" in landed, pilot.events
    assert pilot.go_arounds == 0 and not pilot.events


def test_two_converging_arrivals_sequence_without_nmac(airport, rules, pilots):
    rw = airport.runway("26")
    world = World()
    rng = np.random.default_rng(5)
    for ident, b in (("P1", 150.0), ("P2", 215.0)):
        start = ring_arrival(airport, math.radians(b), 9000, units.ft_to_m(1500), rules.enroute_speed)
        world.add(ident, KinematicAircraft(start),
                  PatternPilot(ident, airport, PilotStyle.draw(rng, rules, pilots), pilots, start, rw), "26")
    closest = []

    def watch(w):
        a, b = w.aircraft["P1"], w.aircraft["P2"]
        if a.airborne and b.airborne and a.active and b.active:
            closest.append((math.hypot(a.state.east - b.state.east, a.state.north - b.state.north),
                            abs(a.state.alt - b.state.alt)))
    landed = fly(world, airport, rules, 2400, watch)
    assert set(landed) == {"P1", "P2"}
    assert abs(landed["P1"] - landed["P2"]) >= 30.0, "the second waits for the runway"
    nmac = [d < units.ft_to_m(500) and dz < units.ft_to_m(100) for d, dz in closest]
    assert not any(nmac)
    assert min(d for d, _ in closest) > 300.0


def test_go_around_when_the_runway_is_occupied(airport, rules, pilots):
    rw = airport.runway("08")
    e, n = rw.from_runway(-900.0, 0.0)
    start = AircraftState(0.0, float(e), float(n), airport.field_elevation + 80.0, rw.heading,
                          units.kt_to_mps(70))
    style = PilotStyle.draw(np.random.default_rng(1), rules, pilots)
    pilot = PatternPilot("P1", airport, style, pilots, start, rw)
    re, rn = rw.from_runway(300.0, 0.0)
    rolling = AircraftState(0.0, float(re), float(rn), airport.field_elevation, rw.heading, 15.0)
    world = World()
    world.add("P1", KinematicAircraft(start), pilot, "08")
    other = world.add("R", KinematicAircraft(rolling),
                      RolloutController(rw, airport.field_elevation, 0.0, 60.0), "08")
    other.airborne = False
    for _ in range(15):
        world.step()
    assert pilot.go_arounds == 1 and "runway occupied by R" in pilot.events[0][1]
    assert pilot.leg in ("upwind", "crosswind")


def test_departure_climbs_out_and_leaves(airport, rules, pilots):
    rw = airport.runway("26")
    e, n = rw.from_runway(0.0, 0.0)
    start = AircraftState(0.0, float(e), float(n), airport.field_elevation + 5.0, rw.heading,
                          units.kt_to_mps(65))
    style = PilotStyle.draw(np.random.default_rng(2), rules, pilots)
    pilot = PatternPilot("D1", airport, style, pilots, start, rw, intent="departure",
                         exit_bearing=math.radians(180))
    world = World()
    ac = world.add("D1", KinematicAircraft(start), pilot, "26")
    while world.time < 600 and math.hypot(ac.state.east, ac.state.north) < 10000:
        world.step()
    assert math.hypot(ac.state.east, ac.state.north) >= 10000
    assert ac.state.north < -8000                           # left toward the south
    assert ac.state.alt > airport.pattern_altitude - units.ft_to_m(150)


def test_right_of_way_rules(airport, rules, pilots):
    rw = airport.runway("26")
    style = PilotStyle.draw(np.random.default_rng(3), rules, pilots)
    me = AircraftState(0.0, 0.0, 5000.0, 700.0, 0.0, 50.0)               # northbound, far out
    pilot = PatternPilot("P1", airport, style, pilots, me, rw)
    right = Traffic("R", AircraftState(0, 1000.0, 6000.0, 700.0, math.radians(270), 50.0), False)
    left = Traffic("L", AircraftState(0, -1000.0, 6000.0, 700.0, math.radians(90), 50.0), False)
    head_on = Traffic("H", AircraftState(0, 0.0, 7000.0, 700.0, math.pi, 50.0), False)
    assert not pilot._has_right_of_way(me, right)     # the one on the right has it
    assert pilot._has_right_of_way(me, left)
    assert not pilot._has_right_of_way(me, head_on)   # head-on: both give way


def test_pilot_config_errors_name_the_key(tmp_path):
    f = tmp_path / "pilots.toml"
    f.write_text(params_path("pilots.toml").read_text().replace("spacing_s = [45, 75]", "spacing_s = [75, 45]"))
    with pytest.raises(ConfigError, match=r"pilots.toml: key 'style.spacing_s': expected \[low, high\]"):
        PilotConfig.load(f)


def test_see_and_avoid_turns_right_and_separates_vertically(airport, rules, pilots):
    rw = airport.runway("26")
    alt = airport.pattern_altitude + 150.0
    a = AircraftState(0.0, 0.0, 6000.0, alt, math.radians(90), 50.0)            # eastbound
    b = AircraftState(0.0, 900.0, 6000.0, alt, math.radians(270), 50.0)         # westbound, head-on
    world = World()
    pa = PatternPilot("A", airport, PilotStyle.draw(np.random.default_rng(1), rules, pilots), pilots, a, rw)
    pb = PatternPilot("B", airport, PilotStyle.draw(np.random.default_rng(2), rules, pilots), pilots, b, rw)
    world.add("A", KinematicAircraft(a), pa, "26")
    world.add("B", KinematicAircraft(b), pb, "26")
    nmac = []
    for _ in range(40):
        world.step()
        sa, sb = world.aircraft["A"].state, world.aircraft["B"].state
        nmac.append(math.hypot(sa.east - sb.east, sa.north - sb.north) < units.ft_to_m(500)
                    and abs(sa.alt - sb.alt) < units.ft_to_m(100))
    assert any("avoid B: turn right, descend" in e for _, e in pa.events), pa.events
    assert any("avoid A: turn right, climb" in e for _, e in pb.events), pb.events
    assert not any(nmac)


def test_continuous_traffic_lands_and_departs_without_nmac(airport, rules, pilots):
    from sitl.traffic.scenes import SceneSpec, run_scene
    spec = SceneSpec(4, 1800.0, 0.3, math.radians(80), 4.0, 1.5)
    r = run_scene(airport, rules, pilots, spec, np.random.default_rng(11))
    ends = [f.end for f in r.flights]
    assert r.runway == "08"                      # the wind blows from 080
    assert ends.count("landed") >= 5 and r.nmac_events == 0
    assert r.wind.shape == (1800, 2) and r.wind.std(axis=0).max() > 0.1   # gusty
    for f in r.flights:
        assert np.all(np.diff(f.frames) == 1)    # 1 Hz, no gaps within a flight


def test_traffic_command(tmp_path):
    import json
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "sitl.cli", "traffic", "--hours", "0.25", "--aircraft", "3",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["nmac_events"] == 0 and s["flights"] >= 3
    assert (tmp_path / "tracks.png").read_bytes()[:4] == b"\x89PNG"


def test_a_fields_habit_is_flown_wide_and_joined_square(airport, rules, pilots):
    """The example habit file: each pilot's downwind 1.5-2 nm abeam and its entry leg
    meeting it at 75-90 degrees, and such a pilot still lands."""
    habit = PilotConfig.load(params_path("examples", "wide-pattern-pilots.toml"))
    rw = airport.runway("26")
    for seed in range(6):
        style = PilotStyle.draw(np.random.default_rng(seed), rules, habit)
        start = ring_arrival(airport, math.radians(200), 10000, units.ft_to_m(1500), rules.enroute_speed)
        route = airport.pattern_route(rw, np.array([start.east, start.north]), style.rules, start.heading)
        legs = [w.leg for w in route]
        k = legs.index("entry45")
        (u0, v0), (u1, v1) = (rw.to_runway(w.east, w.north) for w in route[k - 1:k + 1])
        assert units.nm_to_m(1.5) <= abs(v1) <= units.nm_to_m(2.0)           # the downwind joined, wide
        angle = math.degrees(math.atan2(abs(v0 - v1), abs(u0 - u1)))
        assert 75 <= angle <= 90.001
        assert units.nm_to_m(1.5) - 1 <= math.hypot(u0 - u1, v0 - v1) <= units.nm_to_m(2.0) + 1
    pilot = PatternPilot("P1", airport, style, habit, start, rw)
    world = World()
    world.add("P1", KinematicAircraft(start), pilot, "26")
    assert "P1" in fly(world, airport, rules, 1800, lambda w: None), pilot.events


def test_a_pilots_file_without_a_habit_draws_the_pilots_it_always_did(rules, pilots):
    """The habit's ranges are drawn after the rest: the same seed, the same pilot."""
    habit = PilotConfig.load(params_path("examples", "wide-pattern-pilots.toml"))
    plain = PilotStyle.draw(np.random.default_rng(3), rules, pilots)
    same = PilotStyle.draw(np.random.default_rng(3), rules, replace(habit, downwind_offset_nm=pilots.downwind_offset_nm))
    assert same.spacing_s == plain.spacing_s and same.rules.pattern_speed == plain.rules.pattern_speed
    assert plain.rules.entry_angle == rules.entry_angle and plain.rules.entry_leg == rules.entry_leg
    assert same.rules.entry_angle != rules.entry_angle


def test_a_habits_entry_angle_beyond_square_is_refused(tmp_path):
    f = tmp_path / "pilots.toml"
    f.write_text(params_path("examples", "wide-pattern-pilots.toml").read_text().replace(
        "entry_angle_deg = [75, 90]", "entry_angle_deg = [75, 120]"))
    with pytest.raises(ConfigError, match=r"key 'style.entry_angle_deg': values must be <= 90"):
        PilotConfig.load(f)
