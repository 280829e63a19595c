"""Motion primitives and the kinematic aircraft that flies them."""
import math

import numpy as np
import pytest

from companion import units
from companion.sorts import PrimitiveExecutor
from companion.types import AircraftState
from sitl.vehicle.kinematic import KinematicAircraft


def test_the_paper_grid_of_252(params):
    p = params.primitives
    assert p.size == 252
    assert sorted(set(np.round(units.mps_to_kt(p.airspeed), 6))) == [60, 80, 100, 120]
    assert sorted(set(np.round(np.degrees(p.bank), 6))) == [-30, -15, -7, -2, 0, 2, 7, 15, 30]
    assert sorted(set(np.round(units.mps_to_fpm(p.climb_rate), 6))) == [-1000, -500, -250, 0, 250, 500, 1000]
    assert p.duration == 20 and len(p.times) == 20 and p.times[-1] == 20


def test_end_points_match_the_analytic_coordinated_turn(params):
    p = params.primitives
    start_heading = math.radians(40.0)
    pos, hdg = p.rollout(100.0, -50.0, 700.0, start_heading)
    assert pos.shape == (1, 252, 21, 3) and hdg.shape == (1, 252, 21)
    for a in range(p.size):
        v, phi, w = p.airspeed[a], p.bank[a], p.climb_rate[a]
        vh = math.sqrt(v * v - w * w)
        t = 20.0
        if phi == 0:
            de, dn = vh * t * math.sin(start_heading), vh * t * math.cos(start_heading)
            dpsi = 0.0
        else:
            omega = units.G * math.tan(phi) / vh
            r = vh / omega
            # centre of the turn circle lies to the right (omega > 0) of the track
            ce = 100.0 + r * math.cos(start_heading)
            cn = -50.0 - r * math.sin(start_heading)
            dpsi = omega * t
            ang = start_heading + dpsi
            de = ce - r * math.cos(ang) - 100.0
            dn = cn + r * math.sin(ang) + 50.0
        assert pos[0, a, -1, 0] - 100.0 == pytest.approx(de, abs=1e-6)
        assert pos[0, a, -1, 1] + 50.0 == pytest.approx(dn, abs=1e-6)
        assert pos[0, a, -1, 2] - 700.0 == pytest.approx(w * t, abs=1e-9)
        assert hdg[0, a, -1] - start_heading == pytest.approx(dpsi, abs=1e-12)


def test_positive_bank_turns_right(params):
    p = params.primitives
    a = p.nearest(units.kt_to_mps(80), math.radians(30), 0.0)
    pos, _ = p.rollout(0.0, 0.0, 500.0, 0.0)          # heading north
    assert pos[0, a, 5, 0] > 0                           # drifts east: a right turn


def test_batch_rollout_matches_single_rollouts(params):
    p = params.primitives
    e = np.array([0.0, 500.0, -300.0])
    n = np.array([0.0, 100.0, 2000.0])
    z = np.array([600.0, 700.0, 800.0])
    h = np.array([0.1, 2.0, 4.0])
    batch, _ = p.rollout(e, n, z, h, (3.0, -2.0))
    for i in range(3):
        single, _ = p.rollout(e[i], n[i], z[i], h[i], (3.0, -2.0))
        assert np.allclose(batch[i], single[0])


@pytest.mark.parametrize("wind", [(0.0, 0.0), (4.0, -3.0)])
def test_kinematic_aircraft_flies_a_planned_primitive_exactly(params, wind):
    p = params.primitives
    start = AircraftState(0.0, 0.0, 0.0, 800.0, math.radians(300), units.kt_to_mps(100))
    ex = PrimitiveExecutor(p, params.executor_lead)
    for a in (p.nearest(units.kt_to_mps(60), math.radians(30), units.fpm_to_mps(-1000)),
              p.nearest(units.kt_to_mps(120), math.radians(-15), units.fpm_to_mps(500)),
              p.nearest(units.kt_to_mps(80), 0.0, 0.0)):
        ac = KinematicAircraft(start)
        ex.start(a, start)
        t = 0.0
        while t < p.duration - 1e-9:
            ac.set_targets(ex.targets(t))
            ac.step(1.0, wind)
            t += 1.0
        planned, _ = p.rollout(start.east, start.north, start.alt, start.heading, wind)
        assert np.allclose(ac.state.position, planned[0, a, -1], atol=1e-6), p.describe(a)


def test_executor_refuses_an_unknown_primitive(params):
    ex = PrimitiveExecutor(params.primitives)
    with pytest.raises(ValueError, match="out of range"):
        ex.start(999, AircraftState(0, 0, 0, 500, 0, 50))


# -- an aircraft's primitives: its envelope and its response --------------------------

def _c172p(params):
    from companion.aircraft import Performance
    return params.primitives.for_aircraft(Performance.load())


def test_without_lags_the_response_rollout_is_the_ideal_one(params):
    from dataclasses import replace
    from companion.aircraft import Response
    prims = replace(params.primitives, response=Response(0.0, 0.0, 0.0, substep_s=0.05))
    p = params.primitives
    speed = float(p.airspeed[p.nearest(45.0, 0.0, 0.0)])                # a primitive's own airspeed
    s = AircraftState(0.0, 100.0, -200.0, 800.0, math.radians(40), speed, 0.0, 0.0)
    ideal, ideal_h = params.primitives.rollout(s.east, s.north, s.alt, s.heading)
    pos, hdg = prims.rollout_state(s)
    a = np.arange(params.primitives.size)
    same_start = np.abs(p.airspeed - speed) < 1e-9      # no speed change to take up
    assert same_start.any()
    assert np.abs(pos[a[same_start]] - ideal[0, a[same_start]]).max() < 0.5
    assert np.abs(hdg[a[same_start]] - ideal_h[0, a[same_start]]).max() < 1e-6


def test_the_c172p_cannot_be_asked_for_1000_ft_per_min_up(params):
    prims = _c172p(params)
    climbs = units.mps_to_fpm(prims.climb_rate)
    assert not prims.flyable[climbs > 900].any()
    slow_steep = (np.round(units.mps_to_kt(prims.airspeed)) == 60) & (np.abs(prims.bank) > math.radians(20))
    assert prims.flyable[(climbs <= 550) & ~slow_steep].all()
    assert prims.size == 252 and prims.flyable.sum() == 252 - 36 - 12


def test_the_c172p_is_not_asked_for_a_steep_turn_near_the_stall(params):
    from companion.aircraft import Performance
    perf = Performance.load()
    # 1.2 x 48 kt wings level; the load factor of a 30-degree bank raises it by 7.5 %
    assert units.mps_to_kt(perf.min_airspeed(0.0)) == pytest.approx(57.6, abs=0.05)
    assert units.mps_to_kt(perf.min_airspeed(math.radians(30))) == pytest.approx(57.6 / math.sqrt(math.cos(
        math.radians(30))), abs=0.05)
    prims = _c172p(params)
    kt, bank = np.round(units.mps_to_kt(prims.airspeed)), np.round(np.degrees(np.abs(prims.bank)))
    slow_steep = (kt == 60) & (bank == 30)
    assert not prims.flyable[slow_steep].any()
    level = np.round(units.mps_to_fpm(prims.climb_rate)) == 0
    assert prims.flyable[(kt == 60) & (bank <= 15) & level].all()
    assert prims.flyable[(kt == 80) & (bank == 30) & level].all()


def test_the_response_lags_the_turn_the_climb_and_the_speed(params):
    prims = _c172p(params)
    p = params.primitives
    s = AircraftState(0.0, 0.0, 0.0, 1000.0, 0.0, float(p.airspeed[p.nearest(units.kt_to_mps(80), 0, 0)]))
    pos, hdg = prims.rollout_state(s)
    ideal, ideal_h = p.rollout(s.east, s.north, s.alt, s.heading)
    turn = p.nearest(s.airspeed, math.radians(30), 0.0)
    assert 0 < hdg[turn, -1] < ideal_h[0, turn, -1], "a roll-in first: less heading than the ideal turn"
    climb = p.nearest(s.airspeed, 0.0, units.fpm_to_mps(500))
    assert s.alt < pos[climb, -1, 2] < ideal[0, climb, -1, 2], "the climb builds up"
    faster = AircraftState(0.0, 0.0, 0.0, 1000.0, 0.0, units.kt_to_mps(100))
    fpos, _ = prims.rollout_state(faster)
    straight = p.nearest(s.airspeed, 0.0, 0.0)
    assert fpos[straight, -1, 1] > pos[straight, -1, 1], "from a faster start it goes farther"


def _aircraft_file(tmp_path, extra: str):
    from companion.aircraft import DEFAULT_AIRCRAFT
    path = tmp_path / "type.toml"
    path.write_text(DEFAULT_AIRCRAFT.read_text() + extra)
    return path


def test_a_response_is_chosen_by_name_from_the_aircraft_file(tmp_path):
    from companion.aircraft import Performance
    path = _aircraft_file(tmp_path, "\n[performance.other]\nbank_time_constant_s = 1.5\n"
                                    "speed_time_constant_s = 9.0\nclimb_time_constant_s = 3.5\n")
    default, other = Performance.load(path), Performance.load(path, "other")
    assert (other.response.bank_tau_s, other.response.speed_tau_s, other.response.climb_tau_s) == (1.5, 9.0, 3.5)
    assert default.response != other.response
    assert default.max_descent == other.max_descent, "only the response differs"
    with pytest.raises(ValueError, match=r"type.toml: key 'performance.nope': no response of that name: "
                                         r"this file has arduplane, default, other"):
        Performance.load(path, "nope")
    shipped = Performance.load(response="arduplane")
    assert shipped.response.bank_tau_s > default.response.bank_tau_s, "ArduPlane rolls into a turn slower"


@pytest.mark.parametrize("extra, message", [
    ("\n[performance.other]\nbank_time_constant_s = 1.5\nspeed_time_constant_s = 9.0\n",
     r"key 'performance.other.climb_time_constant_s': missing"),
    ("\n[performance.other]\nbank_time_constant_s = 1.5\nspeed_time_constant_s = 9.0\n"
     "climb_time_constant_s = 3.5\nclimb_tau = 2\n", r"key 'performance.other.climb_tau': unknown key"),
    ("\n[performance.default]\nbank_time_constant_s = 1.5\nspeed_time_constant_s = 9.0\n"
     "climb_time_constant_s = 3.5\n", r"key 'performance.default': 'default' is the \[performance\] table's own"),
])
def test_a_response_table_is_checked_even_when_not_chosen(tmp_path, extra, message):
    from companion.aircraft import Performance
    with pytest.raises(ValueError, match=message):
        Performance.load(_aircraft_file(tmp_path, extra))


def test_the_trees_states_come_from_the_cache(params):
    prims = _c172p(params)
    s = AircraftState(0.0, 0.0, 0.0, 1000.0, 0.0, 0.0 + 1.0)
    end = prims.end_state(150, AircraftState(0.0, 0.0, 0.0, 1000.0, 0.0, 45.0))
    a1 = prims._response_offsets(end)
    a2 = prims._response_offsets(end)
    assert a1[0] is a2[0], "a primitive's end state is looked up, not integrated again"
    b1 = prims._response_offsets(s)
    b2 = prims._response_offsets(s)
    assert b1[0] is not b2[0] and np.array_equal(b1[0], b2[0])


def test_a_planner_for_the_c172p_never_chooses_what_it_cannot_fly(params, airport, rules, costmap):
    from companion.aircraft import Performance
    from companion.sorts import PlanningContext, make_planner
    from companion.types import Agent, Scene
    ctx = PlanningContext(params.for_aircraft(Performance.load()), airport, rules, costmap)
    rw = airport.runway("26")
    e, n = rw.from_runway(-6000.0, 0.0)
    low = AircraftState(0.0, float(e), float(n), airport.field_elevation + 150.0, rw.heading, 45.0)
    for name in ("sorts", "ablation"):
        d = make_planner(name, ctx).decide(Scene(0.0, Agent("A", low, "26"), ()))
        assert ctx.primitives.flyable[d.action], ctx.primitives.describe(d.action)
    assert ctx.primitives.flyable[ctx.reference_action(Scene(0.0, Agent("A", low, "26"), ()))]


def test_primitive_fidelity_flies_the_chosen_primitives_in_jsbsim(tmp_path, params):
    """The sweep end to end on two primitives: a level straight one the
    c172p flies well, and a 1000-ft/min climb it cannot fly."""
    import json
    import subprocess
    import sys
    from sitl_harness import ROOT
    p = params.primitives
    level = p.nearest(units.kt_to_mps(80), 0.0, 0.0)
    steep = p.nearest(units.kt_to_mps(80), 0.0, units.fpm_to_mps(1000))
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "primitive-fidelity", "--actions", f"{level},{steep}",
                          "--jobs", "1", "--out", str(tmp_path)], capture_output=True, text=True, cwd=ROOT,
                         timeout=600)
    assert res.returncode == 0, res.stderr
    runs = [json.loads(line) for line in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert {r["action"] for r in runs} == {level, steep} and len(runs) == 2 * 2 * 3
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [u["action"] for u in summary["cannot_fly"]] == [steep]
    steady_level = [r for r in runs if r["action"] == level and r["wind_kt"] == 0
                    and r["start_airspeed_kt"] == r["primitive"]["airspeed_kt"]]
    assert steady_level and all(r["end_error_m"] < 30.0 for r in steady_level)
    # the same flights scored again against another prediction, without flying
    again = subprocess.run([sys.executable, "-m", "sitl.cli", "primitive-fidelity", "--from",
                            str(tmp_path / "runs.jsonl"), "--ideal", "--fit", "--out", str(tmp_path / "again")],
                           capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert again.returncode == 0, again.stderr
    rescored = [json.loads(line) for line in (tmp_path / "again" / "runs.jsonl").read_text().splitlines()]
    assert [r["flown"] for r in rescored] == [r["flown"] for r in runs], "the same flights"
    assert [r["end_error_m"] for r in rescored] != [r["end_error_m"] for r in runs], "another prediction"
    again_summary = json.loads((tmp_path / "again" / "summary.json").read_text())
    assert again_summary["predicted_with"] == "ideal primitives"
    assert again_summary["response_fit"]["by_group"]["bank_tau_s"]["runs"] == 0, "no turns among these flights"
    assert again_summary["with_the_fit"]["all"]["runs"] > 0
    for args, message in ((["--from", str(tmp_path / "nowhere.jsonl")], "--from"),
                          (["--from", str(tmp_path / "summary.json")], "not a flight of sitl primitive-fidelity"),
                          (["--response", "jet"], "no response of that name")):
        res = subprocess.run([sys.executable, "-m", "sitl.cli", "primitive-fidelity", *args, "--out",
                              str(tmp_path / "x")], capture_output=True, text=True, cwd=ROOT)
        assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, res.stderr
    bad = subprocess.run([sys.executable, "-m", "sitl.cli", "primitive-fidelity", "--actions", "9999"],
                         capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode != 0 and "primitive indices are 0..251" in bad.stderr and "Traceback" not in bad.stderr


def test_the_c172p_planner_spaces_its_landing_by_the_runway_time_the_type_needs(params):
    """On c172p dynamics the runway is busy ~85 s behind a landing (stop,
    taxi clear, the follower's go-around window): the planner for the type
    lands no sooner behind another; the rule switched off stays off."""
    from dataclasses import replace as rep
    from companion.aircraft import Performance
    perf = Performance.load()
    assert perf.landing_spacing_s == 85
    assert params.landing_gap_s == 30, "the kinematic world's planner keeps its own gap"
    assert params.for_aircraft(perf).landing_gap_s == 85
    assert rep(params, landing_gap_s=120.0).for_aircraft(perf).landing_gap_s == 120
    assert rep(params, landing_gap_s=0.0).for_aircraft(perf).landing_gap_s == 0
    assert params.for_aircraft(rep(perf, landing_spacing_s=0.0)).landing_gap_s == 30
