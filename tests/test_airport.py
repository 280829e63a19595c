"""Airport model: runways, active runway, and FAA pattern reference paths."""
import math

import numpy as np
import pytest

from companion import units
from companion.airspace.airport import load_airport
from companion.airspace.arrivals import ring_arrival
from companion.config import ConfigError
from companion.geo import wind_vector

# A second airport, oriented north-south, with right traffic on runway 36:
# nothing about KBTP may be hard-coded for this to work.
SECOND_AIRPORT = """
icao = "KTST"
name = "Test Field"
field_elevation_ft = 600
pattern_altitude_ft_agl = 800
calm_wind_runway = "36"

[[runways]]
ident = "18"
threshold_lat_deg = 45.020
threshold_lon_deg = -93.000
opposite = "36"
pattern = "left"

[[runways]]
ident = "36"
threshold_lat_deg = 45.000
threshold_lon_deg = -93.000
opposite = "18"
pattern = "right"
"""


@pytest.fixture
def second_airport(tmp_path):
    f = tmp_path / "ktst.toml"
    f.write_text(SECOND_AIRPORT)
    return load_airport(f)


def test_kbtp_runways(airport):
    r08, r26 = airport.runway("08"), airport.runway("26")
    assert math.degrees(r08.heading) == pytest.approx(71.9, abs=0.2)
    assert math.degrees(r26.heading) == pytest.approx(251.9, abs=0.2)
    assert r08.length == pytest.approx(1460, abs=20)
    assert airport.field_elevation == pytest.approx(units.ft_to_m(1248))
    assert airport.pattern_altitude - airport.field_elevation == pytest.approx(units.ft_to_m(1000))
    assert r08.pattern_side == r26.pattern_side == 1


def test_active_runway_has_the_greatest_headwind(airport):
    assert airport.active_runway(wind_vector(math.radians(80), 8.0)).ident == "08"
    assert airport.active_runway(wind_vector(math.radians(250), 8.0)).ident == "26"
    assert airport.active_runway((0.0, 0.0)).ident == "26"            # calm-wind runway
    assert airport.active_runway(wind_vector(math.radians(80), 1.0)).ident == "26"   # below calm


def _check_pattern(airport, runway, path, rules):
    """Downwind on the traffic side at pattern altitude, flown opposite to the
    landing direction; the path crosses the landing gate."""
    u, v = runway.to_runway(path.points[:, 0], path.points[:, 1])
    down = np.array([path.leg_at(i) == "downwind" for i in range(len(path.points))])
    assert down.sum() > 10
    d = rules.downwind_offset
    # v > 0 is the pattern side by construction; the downwind lies there, ~d abeam
    assert np.median(v[down]) == pytest.approx(d, rel=0.25)
    track = path.track[down]
    opposite = np.abs(np.angle(np.exp(1j * (track - runway.heading - math.pi))))
    assert np.median(opposite) < math.radians(15)
    abeam_mid = down & (u > 0) & (u < runway.length)
    assert np.allclose(path.points[abeam_mid, 2], airport.pattern_altitude, atol=15)
    assert runway.gate_crossing(path.points[None], rules.gate, airport.field_elevation)[0] > 0
    final = np.array([path.leg_at(i) == "final" for i in range(len(path.points))])
    assert np.all(np.abs(v[final][-5:]) < 30)


@pytest.mark.parametrize("bearing", [0, 45, 90, 135, 180, 225, 270, 315])
def test_second_airport_pattern_from_every_bearing(second_airport, rules, bearing):
    for ident in ("18", "36"):
        rw = second_airport.runway(ident)
        start = ring_arrival(second_airport, math.radians(bearing), 10000, units.ft_to_m(1500),
                             rules.enroute_speed)
        path = second_airport.pattern_path(rw, start, rules)
        _check_pattern(second_airport, rw, path, rules)


def test_second_airport_traffic_sides(second_airport, rules):
    r36, r18 = second_airport.runway("36"), second_airport.runway("18")
    assert math.cos(r36.heading) == pytest.approx(1.0, abs=1e-6)        # north
    # right traffic on 36 (landing north): the downwind is east of the runway
    assert r36.toward_pattern[0] == pytest.approx(1.0)
    # left traffic on 18 (landing south): the downwind is east too
    assert r18.toward_pattern[0] == pytest.approx(1.0)
    start = ring_arrival(second_airport, math.radians(270), 10000, 450, rules.enroute_speed)
    path = second_airport.pattern_path(r36, start, rules)
    down = [i for i in range(len(path.points)) if path.leg_at(i) == "downwind"]
    assert np.all(path.points[down, 0] > 0)
    # arriving from the west (the non-pattern side) it crosses midfield above pattern altitude
    cross = [i for i in range(len(path.points)) if path.leg_at(i) == "crossover"]
    assert cross and path.points[cross, 2].max() > second_airport.pattern_altitude + 100


def test_kbtp_pattern_from_every_bearing(airport, rules):
    for b in range(0, 360, 30):
        for rw in airport.runways:
            start = ring_arrival(airport, math.radians(b), 10000, units.ft_to_m(1500), rules.enroute_speed)
            _check_pattern(airport, rw, airport.pattern_path(rw, start, rules), rules)


def test_gate_needs_alignment_lateral_and_height(airport, rules):
    rw = airport.runway("26")
    elev = airport.field_elevation

    def pass_over(lateral, height, heading_off_deg):
        h = rw.heading + math.radians(heading_off_deg)
        thr_e, thr_n = rw.from_runway(0.0, lateral)
        t = np.linspace(-10, 10, 21)[:, None]
        pts = np.concatenate([np.array([[thr_e, thr_n]]) + t * 40 * np.array([[math.sin(h), math.cos(h)]]),
                              np.full((21, 1), elev + height)], axis=1)
        return rw.gate_crossing(pts[None], rules.gate, elev)[0] > 0

    assert pass_over(0.0, 30.0, 0.0)
    assert not pass_over(250.0, 30.0, 0.0)          # too far from the centreline
    assert not pass_over(0.0, units.ft_to_m(600), 0.0)   # too high
    assert not pass_over(0.0, 30.0, 30.0)           # not aligned
    assert not pass_over(0.0, 30.0, 180.0)          # the wrong way


def test_airport_file_errors_name_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(SECOND_AIRPORT.replace('field_elevation_ft = 600', 'field_elevation_ft = "high"'))
    with pytest.raises(ConfigError, match=r"bad.toml: key 'field_elevation_ft': expected a number"):
        load_airport(bad)
    bad.write_text(SECOND_AIRPORT.replace('opposite = "36"', 'opposite = "99"'))
    with pytest.raises(ConfigError, match=r"runways\[0\].opposite"):
        load_airport(bad)
    bad.write_text(SECOND_AIRPORT.replace('calm_wind_runway = "36"\n', ''))
    with pytest.raises(ConfigError, match="calm_wind_runway': missing"):
        load_airport(bad)
    bad.write_text(SECOND_AIRPORT + "\npatern_altitude = 3\n")
    with pytest.raises(ConfigError, match="patern_altitude': unknown key"):
        load_airport(bad)
    bad.write_text("icao = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_airport(bad)
    with pytest.raises(ConfigError, match="file not found"):
        load_airport(tmp_path / "nope.toml")


def test_reference_path_from_a_recorded_track():
    from companion.airspace.refpath import ReferencePath
    pts = np.stack([np.arange(50) * 45.0, np.zeros(50), np.full(50, 700.0)], axis=-1)
    path = ReferencePath.from_track(pts, np.arange(50.0), runway="26")
    assert path.speed == pytest.approx(np.full(50, 45.0))
    assert path.time[-1] == pytest.approx(49.0)
    assert path.distance_to(np.array([[100.0, 30.0, 700.0]]))[0] == pytest.approx(30.0)
    with pytest.raises(ValueError, match="increase"):
        ReferencePath.from_track(pts, np.zeros(50))


def _legs(path):
    order = []
    for k in path.leg:
        name = path.leg_names[k]
        if not order or order[-1] != name:
            order.append(name)
    return order


def _joined_start(ap, rw, rules, u, v, heading, alt):
    from companion.types import AircraftState
    e, n = rw.from_runway(u, v)
    return AircraftState(0.0, float(e), float(n), alt, heading % (2 * math.pi), rules.pattern_speed)


@pytest.mark.parametrize("ap_name", ["kbtp", "second"])
def test_an_aircraft_already_on_the_downwind_or_base_flies_the_pattern_on(airport, second_airport, rules, ap_name):
    """First seen (or engaged) on the downwind or the base leg, an aircraft
    flies the pattern on from there, not a crossover and a teardrop back to
    the 45 entry (which took 4-5 min instead of 1-2)."""
    ap = airport if ap_name == "kbtp" else second_airport
    for rw in ap.runways:
        g = ap._geometry(rw, rules)
        tpa, d = g["tpa"], g["d"]
        downwind = rw.heading + math.pi
        for u in (rw.length / 2, -300.0, g["u_base"] - 300.0):     # midfield, past abeam, extended
            s = _joined_start(ap, rw, rules, u, d + 200, downwind + math.radians(15), tpa - 50)
            assert ap.pattern_leg(rw, s.east, s.north, s.alt, s.heading, rules) == "downwind"
            path = ap.pattern_path(rw, s, rules)
            assert _legs(path)[-3:] == ["base", "final", "rollout"]
            assert set(_legs(path)) <= {"downwind", "base", "final", "rollout"}
            # it stays by the downwind line until its base turn, and lands within two minutes or so
            uu, vv = rw.to_runway(path.points[:, 0], path.points[:, 1])
            on_dw = path.leg == path.leg_names.index("downwind")
            assert np.all(np.abs(vv[on_dw] - d) < 400)
            assert np.all(np.diff(uu[on_dw]) < 1.0)                 # never back the way it came
            end = int(np.flatnonzero(path.leg == path.leg_names.index("rollout"))[0])
            assert path.time[end] < (u - g["u_base"] + 2 * d + abs(g["u_base"])) / rules.final_speed
        # on the base leg, headed for the centreline, a few hundred feet below pattern altitude
        e0, n0 = rw.from_runway(g["u_base"], d * 0.6)
        e1, n1 = rw.from_runway(g["u_base"], 0.0)
        s = _joined_start(ap, rw, rules, g["u_base"], d * 0.6, math.atan2(e1 - e0, n1 - n0), tpa - 60)
        assert ap.pattern_leg(rw, s.east, s.north, s.alt, s.heading, rules) == "base"
        assert _legs(ap.pattern_path(rw, s, rules)) == ["base", "final", "rollout"]


def test_not_in_the_pattern_is_an_arrival_and_a_low_base_a_go_around(airport, rules):
    """Far above pattern altitude, headed the wrong way, or low on base (where a
    new pattern is a go-around, not the approach continued): the 45 entry as
    before. Without the altitude (the pattern pilots' routes) nothing changes."""
    rw = airport.runway("26")
    g = airport._geometry(rw, rules)
    downwind = rw.heading + math.pi
    e0, n0 = rw.from_runway(g["u_base"], g["d"] / 2)
    e1, n1 = rw.from_runway(g["u_base"], 0.0)
    to_centreline = math.atan2(e1 - e0, n1 - n0)
    assert airport.pattern_leg(rw, e0, n0, g["tpa"] - 60, to_centreline, rules) == "base"
    cases = [(rw.length / 2, g["d"], downwind, g["tpa"] + 300),         # 1000 ft above it
             (rw.length / 2, g["d"], rw.heading, g["tpa"]),             # the upwind's heading
             (g["u_base"], g["d"] / 2, to_centreline, airport.field_elevation + 60)]   # 200 ft on base
    for u, v, heading, alt in cases:
        s = _joined_start(airport, rw, rules, u, v, heading, alt)
        assert airport.pattern_leg(rw, s.east, s.north, s.alt, s.heading, rules) is None
        assert "entry45" in _legs(airport.pattern_path(rw, s, rules))
    s = _joined_start(airport, rw, rules, rw.length / 2, g["d"], downwind, g["tpa"])
    route = airport.pattern_route(rw, np.array([s.east, s.north]), rules, s.heading)
    assert [w.leg for w in route][:3] == ["crossover", "arrival", "entry45"]
