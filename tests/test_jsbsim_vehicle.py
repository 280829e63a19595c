"""The JSBSim aircraft and its guided autopilot, flown on sim time."""
import dataclasses
import math

import pytest

from companion import units
from companion.airspace.airport import load_airport
from companion.config import ConfigError
from companion.types import AircraftState
from sitl.vehicle.aircraft_params import AircraftParams
from companion.types import MissionItem
from sitl.vehicle.autopilot import NAV_LAND
from sitl.vehicle.jsbsim_fdm import Controls, FdmError
from sitl.vehicle.jsbsim_vehicle import JSBSimVehicle

AIRPORT = load_airport()
PARAMS = AircraftParams.load()


def fly(v, seconds, wind=(0.0, 0.0), until=None):
    for _ in range(int(round(seconds / 0.05))):
        v.step(0.05, wind)
        if v.crash or (until and until(v)):
            break
    return v


def airborne(ident="A", east=3000.0, north=3000.0, height_ft=2000, heading_deg=90, kt=90,
             wind=(0.0, 0.0), params=PARAMS):
    v = JSBSimVehicle(ident, params, AIRPORT, seed=3)
    v.start_air(AircraftState(0, east, north, AIRPORT.field_elevation + units.ft_to_m(height_ft),
                              math.radians(heading_deg), units.kt_to_mps(kt)), wind_en=wind)
    return v


def test_guided_targets_are_tracked_in_wind():
    wind = (4.0, -3.0)
    v = airborne(wind=wind)
    g = v.autopilot.guided
    alt0 = v.sample.alt
    g.heading, g.heading_type, g.lateral_accel = math.radians(0), 1, 3.0
    g.altitude, g.climb_rate = alt0 + units.ft_to_m(500), 2.5
    fly(v, 30, wind)
    assert abs(units.mps_to_fpm(v.sample.climb) - units.mps_to_fpm(2.5)) < 80   # climbing at the rate
    assert math.degrees(abs(math.remainder(v.sample.yaw, 2 * math.pi))) < 2
    fly(v, 120, wind)
    assert abs(v.sample.alt - g.altitude) < units.ft_to_m(15)
    g.airspeed = units.kt_to_mps(75)
    fly(v, 60, wind)
    assert abs(units.mps_to_kt(v.sample.cas) - 75) < 1.5
    assert abs(v.sample.alt - g.altitude) < units.ft_to_m(30)
    assert v.crash is None


def test_bank_respects_the_lateral_acceleration_limit():
    v = airborne()
    g = v.autopilot.guided
    g.heading, g.heading_type, g.lateral_accel = math.radians(270), 1, 2.0
    worst = 0.0
    for _ in range(200):
        v.step(0.05)
        worst = max(worst, abs(v.sample.roll))
    assert math.degrees(worst) < math.degrees(math.atan(2.0 / units.G)) + 3


def test_loiter_circles_the_entry_point():
    v = airborne()
    centre = v.autopilot.local(v.sample)
    assert v.autopilot.set_mode("LOITER", v.sample)
    fly(v, 120)
    dists = []
    for _ in range(60):
        fly(v, 1)
        dists.append(math.dist(v.autopilot.local(v.sample), centre))
    r = PARAMS.limits.loiter_radius
    assert max(abs(d - r) for d in dists) < 0.3 * r


def test_rtl_goes_home():
    v = airborne(east=6000, north=0)
    assert v.autopilot.set_mode("RTL", v.sample)
    fly(v, 300)
    assert math.dist(v.autopilot.local(v.sample), v.autopilot.nav.center) < 2.5 * PARAMS.limits.loiter_radius


def final_approach(runway="26", nm=3.0, wind=(0.0, 0.0), aim_m=150.0, land_at=None):
    rw = AIRPORT.runway(runway)
    e, n = rw.from_runway(-units.nm_to_m(nm), 0)
    alt = AIRPORT.field_elevation + units.nm_to_m(nm) * math.tan(math.radians(3))
    v = JSBSimVehicle("L", PARAMS, AIRPORT, seed=5)
    v.start_air(AircraftState(0, float(e), float(n), alt, rw.heading, units.kt_to_mps(75)),
                wind_en=wind)
    ae, an = land_at if land_at else rw.from_runway(aim_m, 0)
    lat, lon, _ = AIRPORT.frame.to_geodetic(float(ae), float(an), AIRPORT.field_elevation)
    fr = AIRPORT.frame
    v.autopilot.set_mission([MissionItem(0, 16, fr.lat0_deg, fr.lon0_deg, AIRPORT.field_elevation),
                             MissionItem(1, NAV_LAND, lat, lon, AIRPORT.field_elevation)])
    assert v.autopilot.set_mode("AUTO", v.sample)
    return v, rw


def test_auto_landing_from_a_3nm_final_stops_on_the_runway():
    wind = (3.0, 1.0)        # a headwind and a little crosswind on 26
    v, rw = final_approach(wind=wind)
    fly(v, 400, wind, until=lambda x: x.landed)
    assert v.crash is None and v.landed, v.autopilot.nav.events
    td = v.monitor.touchdowns[0]
    assert td.runway == "26"
    assert units.mps_to_fpm(td.sink) < 500
    u, lateral = rw.to_runway(*v.state.position[:2])
    assert 0 < u < rw.length and abs(lateral) < rw.width / 2
    assert v.sample.groundspeed < PARAMS.landing.stopped_speed and not v.autopilot.armed
    phases = [e for _, e in v.autopilot.nav.events if e.startswith("landing")]
    assert phases == ["landing: final approach", "landing: flare", "landing: touchdown",
                      "landing: stopped, disarmed"]


@pytest.mark.parametrize("wind_from_deg, wind_kt", [(5.1, 3.0), (341.7, 9.9)])
def test_the_brakes_are_eased_near_the_stop(wind_from_deg, wind_kt):
    """Held full to walking pace, JSBSim's gear pitched the c172p at ~3 kt
    onto its propeller in these winds (seed 404's episodes 71 and 94: -115
    deg/s in 0.05 s); eased off below 3 m/s, the nose comes down gently."""
    from companion.geo import wind_vector
    wind = wind_vector(math.radians(wind_from_deg), units.kt_to_mps(wind_kt))
    v, rw = final_approach(wind=wind)
    nose_down = []

    def slow_on_the_wheels(x):
        if x.sample.wow and x.sample.groundspeed < 6.0:
            nose_down.append(math.degrees(x.sample.q))
        return x.landed
    fly(v, 400, wind, until=slow_on_the_wheels)
    assert v.crash is None and v.landed
    assert nose_down and min(nose_down) > -5.0


def test_a_stopped_aircraft_is_held_at_rest_until_armed_again():
    """JSBSim's gear once rocked a stopped c172p in a 10-kt wind onto its nose;
    parked, it stands still, its clock runs on, and armed it flies on in time."""
    wind = (5.0, 0.9)                                        # 10 kt down runway 26
    v, rw = final_approach(wind=wind)
    fly(v, 400, wind, until=lambda x: x.landed)
    assert v.landed and v.parked
    stood, t_stop = v.sample, v.sample.t
    fly(v, 60, wind)
    s = v.sample
    assert v.crash is None and v.landed
    assert (s.lat, s.lon, s.alt, s.pitch, s.roll, s.yaw) == (stood.lat, stood.lon, stood.alt,
                                                             stood.pitch, stood.roll, stood.yaw)
    assert s.groundspeed == 0.0 and s.q == 0.0 and s.nz == 1.0
    assert s.t == pytest.approx(t_stop + 60.0, abs=1e-6) and v.state.t == s.t
    v.autopilot.armed = True                                 # a new flight from where it stood
    assert not v.parked
    fly(v, 1, wind)
    assert v.sample.t == pytest.approx(t_stop + 61.0, abs=1e-6)
    assert v.crash is None


@pytest.mark.parametrize("out_m, off_m, wind", [(1800.0, 290.0, (3.0, 1.0)), (1000.0, 160.0, (-2.0, 4.0))])
def test_the_auto_landing_captures_the_centreline_from_the_handover_funnels_edge(out_m, off_m, wind):
    """Handed over within the short-final funnel (1:6 beyond 900 m), off the
    centreline by nearly its width: the AUTO landing lines up and stops on the runway."""
    from companion.autonomy.approach import handover_item, landing_mission, short_final
    rw = AIRPORT.runway("26")
    ap = PARAMS.approach
    e, n = rw.from_runway(-out_m, off_m)
    alt = AIRPORT.field_elevation + (out_m + ap.aim_distance) * math.tan(ap.glide_slope)
    start = AircraftState(0.0, float(e), float(n), alt, rw.heading, ap.approach_speed + 5.0)
    assert short_final(rw, start, AIRPORT.field_elevation, ap)
    far = AircraftState(0.0, *map(float, rw.from_runway(-out_m, off_m * 1.25)), alt, rw.heading, 35.0)
    assert not short_final(rw, far, AIRPORT.field_elevation, ap)
    v = JSBSimVehicle("L", PARAMS, AIRPORT, seed=5)
    v.start_air(start, wind_en=wind)
    v.autopilot.set_mission(landing_mission(AIRPORT, rw, ap), current=handover_item(rw, start))
    assert v.autopilot.set_mode("AUTO", v.sample)
    v.autopilot.airspeed_override = ap.approach_speed       # DO_CHANGE_SPEED, as the companion sends it in AUTO
    fly(v, 400, wind, until=lambda x: x.landed)
    assert v.crash is None and v.landed, v.autopilot.nav.events
    u, lateral = rw.to_runway(*v.state.position[:2])
    assert 0 < u < rw.length and abs(lateral) < rw.width / 2
    v.close()


def test_landing_in_a_field_is_a_crash():
    v, rw = final_approach(nm=1.5, land_at=AIRPORT.runway("26").from_runway(200, 400))
    fly(v, 300)
    assert v.crash is not None and "off the runway" in v.crash.reason
    frozen = v.state
    fly(v, 5)
    assert v.state == frozen                   # a wreck does not move


def test_hard_impact_on_the_runway_is_a_crash():
    """An uncontrolled dive (stick forward, full power) onto the runway."""
    rw = AIRPORT.runway("26")
    e, n = rw.from_runway(100, 0)
    v = airborne(east=float(e), north=float(n), height_ft=120, heading_deg=math.degrees(rw.heading),
                 kt=100)
    v.autopilot.update = lambda sample, dt: Controls(elevator=0.5, throttle=1.0)
    fly(v, 30)
    assert v.crash is not None and "hard impact" in v.crash.reason, v.crash
    assert v.monitor.touchdowns[0].runway == "26"


def test_runway_start_rests_on_the_gear():
    rw = AIRPORT.runway("08")
    v = JSBSimVehicle("G", PARAMS, AIRPORT, seed=1)
    e, n = rw.from_runway(20, 0)
    v.start_runway(float(e), float(n), rw.heading)
    fly(v, 10)
    assert v.crash is None and v.on_ground
    assert v.sample.groundspeed < 0.1
    assert abs(v.sample.agl - PARAMS.cg_height) < 0.1


def test_unknown_model_and_bad_params_are_named(tmp_path):
    bad = dataclasses.replace(PARAMS, model="no-such-plane")
    with pytest.raises(FdmError, match="no-such-plane"):
        JSBSimVehicle("X", bad, AIRPORT, seed=0)
    text = open(PARAMS.source).read().replace("airspeed_max_kt = 120", "airspeed_max_kt = 40")
    path = tmp_path / "ac.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match="airspeed_max_kt"):
        AircraftParams.load(path)


def test_landings_command_stops_on_the_runway_in_every_default_wind():
    import json
    import subprocess
    import sys
    from pathlib import Path
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "landings"], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parent.parent, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    rows = [json.loads(line) for line in res.stdout.splitlines()]
    assert len(rows) == 10 and all(r["outcome"] == "stopped" for r in rows)
    assert max(r["touchdown_sink_fpm"] for r in rows) < 500
    assert all(abs(r["stop_off_centreline_m"]) < 5 for r in rows)
    # the runway is occupied from the threshold to the stop: a landing roll, not an instant
    assert all(10 < r["threshold_to_stop_s"] < 60 for r in rows)


class _DivingPlanner:
    """A real, if bad, planner: always straight ahead descending at 500 ft/min,
    so an aircraft 200 m off the centreline is never established for the
    landing and sinks toward the ground."""
    name = "diving"
    guarded = True
    decision_interval_s = None

    def __init__(self, ctx):
        self.ctx = ctx
        p = ctx.primitives
        self.action = p.nearest(units.kt_to_mps(80), 0.0, units.fpm_to_mps(-500))
        self.calls = []

    def decide(self, scene, budget_s=None):
        from companion.sorts import Decision
        self.calls.append(scene.time)
        return Decision(self.action, 0.0)


@pytest.mark.parametrize("start_u, lateral, why", [
    # over the runway already, outside the handover funnel (250 m here): the missed approach
    (100.0, 300.0, "missed approach"),
    # short of it, off the final: the stabilised-approach gate at 300 ft
    (-1500.0, 300.0, "unstabilised"),
])
def test_a_planner_low_without_a_handover_goes_around(ctx, start_u, lateral, why):
    """Low and not handed over to the AUTO landing, over the runway or below
    the gate: the planner's pilot climbs out on the runway heading to the
    go-around height, then plans a new pattern, instead of flying on into
    the ground (the diving planner would)."""
    from companion.autonomy.pilot import Landing, PlannerPilot
    from sitl.traffic.controllers import TrafficController
    from sitl.world import World
    rw = AIRPORT.runway("26")
    e, n = rw.from_runway(start_u, lateral)
    v = JSBSimVehicle("G", PARAMS, AIRPORT, seed=4)
    v.start_air(AircraftState(0, float(e), float(n), AIRPORT.field_elevation + units.ft_to_m(400),
                              rw.heading, units.kt_to_mps(80)))
    planner = _DivingPlanner(ctx)
    pilot = PlannerPilot("G", planner, ctx.primitives, 5.0, 1.0, Landing(AIRPORT, rw, PARAMS.approach))
    ctrl = TrafficController(pilot, v, rw, 1.0, 30.0)
    world = World((0.0, 0.0), 0.05)
    world.add("G", v, ctrl, "26")
    lowest, climb_headings, done_at = math.inf, [], None
    while world.time < 240 and v.crash is None and done_at is None:
        world.step()
        height = v.state.alt - AIRPORT.field_elevation
        lowest = min(lowest, height)
        if pilot.climbing_out and height > units.ft_to_m(300):
            climb_headings.append(math.degrees(abs(math.remainder(v.state.heading - rw.heading,
                                                                  2 * math.pi))))
        if any(e == "climb-out done" for _, e in pilot.events):
            done_at = world.time
    assert v.crash is None, v.crash
    assert done_at is not None, "the climb-out should end at the go-around height"
    assert v.state.alt - AIRPORT.field_elevation > PARAMS.approach.go_around_height - 20.0
    assert any(e.startswith(why) for _, e in pilot.events), pilot.events
    assert pilot.go_arounds == 1
    assert lowest > units.ft_to_m(200), f"sank to {units.m_to_ft(lowest):.0f} ft"
    assert climb_headings and max(climb_headings) < 10.0, "the climb-out holds the runway heading"
    world.step()
    assert planner.calls[-1] >= done_at, "a new decision right after the climb-out"
    assert not pilot.handed_over


class _Straight:
    """Flies one heading and altitude (an intruder that does not manoeuvre)."""
    finished = False

    def __init__(self, targets):
        self.targets = targets

    def update(self, t, own, view):
        return self.targets


def test_in_process_sorts_traffic_goes_around_from_the_auto_landing_like_the_app(ctx):
    """The watch over the final is the pilot's, so SoRTS traffic in the SITL
    goes around as the companion does: an opposite-direction aircraft on the
    final, handed over to AUTO, and it climbs out on the runway heading."""
    from companion.autonomy.pilot import Landing, PlannerPilot
    from companion.sorts import make_planner
    from companion.types import GuidedTargets
    from sitl.traffic.controllers import TrafficController
    from sitl.world import World
    rw = AIRPORT.runway("26")
    e, n = rw.from_runway(-2400.0, 0.0)
    alt = AIRPORT.field_elevation + 2550 * math.tan(math.radians(3))
    own = JSBSimVehicle("OWN", PARAMS, AIRPORT, seed=5)
    own.start_air(AircraftState(0, float(e), float(n), alt, rw.heading, units.kt_to_mps(70)))
    pilot = PlannerPilot("OWN", make_planner("sorts", ctx), ctx.primitives, 5.0, 1.0,
                         Landing(AIRPORT, rw, PARAMS.approach))
    ctrl = TrafficController(pilot, own, rw, 1.0, 30.0)
    ie, inn = rw.from_runway(-300.0, 0.0)
    back = (rw.heading + math.pi) % (2 * math.pi)
    intruder = JSBSimVehicle("OPP", PARAMS, AIRPORT, seed=6)
    intruder.start_air(AircraftState(0, float(ie), float(inn), alt - 60.0, back, units.kt_to_mps(70)))
    world = World((0.0, 0.0), 0.05)
    world.add("OWN", own, ctrl, "26")
    world.add("OPP", intruder, _Straight(GuidedTargets(units.kt_to_mps(70), 0.0, alt - 60.0, back, 2.0)), "08")
    handed_over = False
    while world.time < 60 and not any(w.startswith("go around") for _, w in pilot.events):
        world.step()
        handed_over |= ctrl.landing
    assert handed_over, "it handed over on the short final first"
    assert any(w.startswith("go around: traffic OPP") for _, w in pilot.events), pilot.events
    assert own.autopilot.mode == "GUIDED" and not ctrl.landing and pilot.climbing_out
    for _ in range(200):
        world.step()
    assert own.state.alt > alt - 20.0 and own.state.climb_rate > 0, "climbing out, not landing"
    assert not ctrl.landing and own.autopilot.mode == "GUIDED"
    # on the runway heading, or, with the intruder head-on there, on the escape (which climbs too)
    escaped = any(w.startswith("escape:") and "climbing out" in w for _, w in pilot.events)
    assert escaped or abs(math.remainder(own.state.heading - rw.heading, 2 * math.pi)) < math.radians(15)


@pytest.mark.parametrize("seed, wind_from_relative_deg, wind_kt", [(2, 90, 10), (12, 45, 13), (17, -45, 13)])
def test_a_gusty_crosswind_rollout_stays_wings_level_on_its_wheels(seed, wind_from_relative_deg, wind_kt):
    """Moderate turbulence in a crosswind, three gust seeds where the rollout
    with the aileron neutral went onto one main wheel and the nose wheel and
    struck the propeller (`sitl landings --turbulence moderate --seeds 20`)."""
    from sitl.experiments.landings import fly_landing
    r = fly_landing(AIRPORT, PARAMS, "26", 3.0, wind_from_relative_deg, wind_kt, "moderate", seed)
    assert r["outcome"] == "stopped", r["crash"]
    assert abs(r["stop_off_centreline_m"]) < 5


def test_landings_seeds_need_turbulence_and_name_the_option():
    import subprocess
    import sys
    from pathlib import Path
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "landings", "--seeds", "3"], capture_output=True,
                         text=True, cwd=Path(__file__).resolve().parent.parent, timeout=120)
    assert res.returncode != 0 and "--seeds" in res.stderr and "--turbulence" in res.stderr
    assert "Traceback" not in res.stderr


def test_refuel_puts_back_what_every_tank_held_at_the_start():
    """Hours of primitives on one firmware ran the c172p's tanks dry; the
    fidelity sweep refuels before each case."""
    v = JSBSimVehicle("F", PARAMS, AIRPORT, seed=1)
    v.start_air(AircraftState(0.0, 0.0, 0.0, AIRPORT.field_elevation + 900.0, 0.0, units.kt_to_mps(90)))
    tanks = v.fdm._tanks()
    full = [v.fdm.fdm[t] for t in tanks]
    assert len(tanks) >= 2 and all(x > 0 for x in full)
    for t in tanks:
        v.fdm.fdm[t] = 1.0
    v.fdm.refuel()
    assert [v.fdm.fdm[t] for t in tanks] == pytest.approx(full, abs=0.01)
