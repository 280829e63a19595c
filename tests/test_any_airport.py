"""Flying at the imported airports: a runway the aircraft can stop on, an
engine leaned as the air thins, and the demo landing at a field with a
right-hand pattern."""
import json
import math
import subprocess
import sys

import pytest

from companion import units
from companion.aircraft import Performance
from companion.airspace.airport import RunwayTooShort, load_airport
from companion.config import params_path
from companion.geo import wind_vector
from sitl.scenario import DEFAULT_SCENARIO, load_scenario
from sitl.vehicle.aircraft_params import AircraftParams
from sitl.vehicle.jsbsim_fdm import JSBSimFDM


def airport(name):
    return load_airport(params_path("airports", f"{name}.toml"))


def test_the_landing_needs_more_runway_as_the_air_thins():
    perf = Performance.load()
    assert perf.runway_needed(0.0) == pytest.approx(units.ft_to_m(2590))
    assert units.isa_density_ratio(units.ft_to_m(6874)) == pytest.approx(0.815, abs=0.005)
    assert perf.runway_needed(units.ft_to_m(6874)) > perf.runway_needed(units.ft_to_m(1248)) * 1.15


def test_the_wind_s_runway_is_passed_over_when_it_is_too_short():
    """Meadow Lake in a west wind: 26 (607 m of gravel) has the headwind, 15/33 (1,825 m) the length."""
    k00v = airport("k00v")
    wind = wind_vector(math.radians(250), units.kt_to_mps(8))
    assert k00v.active_runway(wind).ident == "26"
    needed = Performance.load().runway_needed(k00v.field_elevation)
    assert k00v.runway("26").length < needed < k00v.runway("15").length
    assert k00v.active_runway(wind, needed).ident in ("15", "33")
    assert airport("kbtp").active_runway(wind, needed).ident == "26"        # KBTP's runway is long enough


def test_an_airport_with_no_runway_long_enough_is_refused_before_a_flight(capsys):
    with pytest.raises(RunwayTooShort, match=r"K12N: no runway is long enough .* needs 803 m .* 394 m"):
        load_scenario(DEFAULT_SCENARIO, params_path("airports", "k12n.toml"))
    from companion.cli import main
    code = main(["run", "--connect", "udpin:127.0.0.1:1", "--airport", str(params_path("airports", "k12n.toml")),
                 "--max-wall", "0.1"])
    assert code == 2 and "no runway is long enough" in capsys.readouterr().err


@pytest.mark.parametrize("field, feet, mixture", [("kbtp", 3000, 1.0), ("k00v", 9000, 0.8), ("k00v", 11000, 0.75)])
def test_the_engine_is_leaned_so_the_c172p_holds_level_flight_up_high(field, feet, mixture):
    """Full rich, JSBSim's c172p makes 34 hp at 9,000 ft and cannot trim; leaned for best power it
    trims (start_air raises otherwise) and makes its power at full throttle."""
    params = AircraftParams.load()
    ap = airport(field)
    f = JSBSimFDM(params, ap.frame, ap.field_elevation)
    try:
        f.start_air(0.0, 0.0, units.ft_to_m(feet), 0.0, units.kt_to_mps(75))
        assert f.fdm["fcs/mixture-cmd-norm"] == pytest.approx(mixture, abs=1e-3)
        f.fdm["fcs/throttle-cmd-norm"] = 1.0
        for _ in range(240):
            f.run()
        assert f.fdm["propulsion/engine/power-hp"] > 140          # full rich: 34 hp at 9,000 ft, none at 11,000
    finally:
        f.close()


@pytest.mark.slow
def test_the_demo_lands_at_a_field_with_a_right_hand_pattern(tmp_path):
    """Palo Alto, 31 right traffic: the companion's reference pattern is on 31's right, and it lands there."""
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "companion.cli", "demo", "--airport",
                        str(params_path("airports", "kpao.toml")), "--out", str(out)],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["ownship"]["touchdown"]["runway"] == "31"
    records = [json.loads(line) for line in (out / "companion" / "decisions.jsonl").read_text().splitlines()]
    refs = [rec for rec in records if rec["type"] == "reference"]
    assert refs[-1]["runway"] == "31"            # (a first choice in the unsettled wind estimate may differ)
    assert records[0]["airport"].endswith("kpao.toml")


def test_at_a_high_field_the_planner_asks_less_of_the_type():
    """The c172p's numbers were measured at KBTP's pattern altitude; at Meadow Lake's (7,874 ft) its stall
    is a faster true airspeed and its climb about half, so the slow and the steep primitives go."""
    from companion.sorts import load_planner_params
    perf = Performance.load()
    assert perf.at_altitude(airport("kbtp").pattern_altitude) is perf        # where it was measured: unchanged
    high = perf.at_altitude(airport("k00v").pattern_altitude)
    assert units.mps_to_kt(high.stall_speed) == pytest.approx(52.3, abs=0.2)
    assert units.mps_to_fpm(high.max_climb(units.kt_to_mps(80))) == pytest.approx(365, abs=5)
    params = load_planner_params()
    low_set, high_set = (params.for_aircraft(p).primitives for p in (perf, high))
    assert high_set.flyable.sum() < low_set.flyable.sum()
    assert not (high_set.flyable & (high_set.climb_rate > units.fpm_to_mps(400))).any()
    assert (high_set.flyable <= low_set.flyable).all()


def test_on_a_short_runway_the_touchdown_is_aimed_nearer_the_threshold():
    from companion.aircraft import ApproachProfile
    from companion.autonomy.approach import landing_mission
    approach = ApproachProfile.load()
    kbtp, kpao = airport("kbtp"), airport("kpao")
    assert approach.aim_for(kbtp.runway("26")) == approach.aim_distance == 300       # 1,460 m: the usual point
    assert approach.aim_for(kpao.runway("31")) == pytest.approx(kpao.runway("31").length / 4)   # 792 m: 198 m
    land = landing_mission(kpao, kpao.runway("31"), approach)[-1]
    e, n, _ = kpao.frame.to_local(land.lat, land.lon, kpao.field_elevation)
    assert kpao.runway("31").to_runway(e, n)[0] == pytest.approx(198, abs=1)
