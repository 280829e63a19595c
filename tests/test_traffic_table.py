"""The ADS-B traffic table (companion.link.traffic): which reports are believed,
how tracks are kept, timed and extrapolated, and what the planner gets."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from companion.airspace.airport import load_airport
from companion.link.traffic import (FLAG_ALTITUDE, FLAG_COORDS, FLAG_HEADING, FLAG_VELOCITY,
                                    FLAG_VERTICAL_VELOCITY, AdsbReport, TrafficConfig, TrafficTable)

AP = load_airport()
ALL_FLAGS = FLAG_COORDS | FLAG_ALTITUDE | FLAG_HEADING | FLAG_VELOCITY | FLAG_VERTICAL_VELOCITY
POSITION_ONLY = FLAG_COORDS | FLAG_ALTITUDE
ICAO = 0xABC123
OWN = np.array([0.0, 0.0, 700.0])       # ownship over the airport reference point
NO_WIND = (0.0, 0.0)


def table(**config) -> TrafficTable:
    return TrafficTable(AP.frame, AP.field_elevation, TrafficConfig(**config))


def report(east=1000.0, north=2000.0, alt=700.0, *, icao=ICAO, course=0.0, speed=50.0, climb=0.0,
           flags=ALL_FLAGS, tslc=0, callsign="N123AB") -> AdsbReport:
    """A report of an aircraft at local (east, north, alt MSL), course in rad."""
    lat, lon, a = AP.frame.to_geodetic(east, north, alt)
    return AdsbReport(icao, callsign, lat, lon, a, True, course, speed, climb, flags, tslc)


def along(start, course, speed, dt, climb=0.0):
    """Where straight flight from `start` is after dt seconds."""
    e, n, a = start
    return (e + speed * math.sin(course) * dt, n + speed * math.cos(course) * dt, a + climb * dt)


def flying_north(tab, t_rx_list, start=(0.0, 1000.0, 700.0), speed=50.0, icao=ICAO):
    """Feed 1-Hz reports (tslc 0) of an aircraft flying north; returns the results."""
    out = []
    for k, t_rx in enumerate(t_rx_list):
        pos = along(start, 0.0, speed, k)
        out.append(tab.ingest(report(*pos, icao=icao, speed=speed), t_rx, OWN))
    return out


def local(track):
    return np.asarray(track.position, dtype=float)


# -- a valid report, repeats -------------------------------------------------------------

def test_first_report_is_new_and_the_next_one_is_accepted():
    tab = table()
    assert tab.ingest(report(0.0, 1000.0), 10.0, OWN) == "new"
    assert tab.ingest(report(0.0, 1050.0), 11.0, OWN) == "accepted"
    tr = tab.tracks[ICAO]
    assert tr.reports == 2
    assert len(tr.history) == 2
    np.testing.assert_allclose(local(tr), [0.0, 1050.0, 700.0], atol=1e-3)
    assert tr.id == "ABC123"
    assert tab.counts["new"] == 1 and tab.counts["accepted"] == 1


def test_the_same_report_forwarded_again_is_a_repeat_and_adds_no_history():
    tab = table()
    r = report(0.0, 1000.0)
    tab.ingest(r, 10.0, OWN)
    again = replace(r, tslc=1)          # ArduPilot re-sends it a second later, one second older
    assert tab.ingest(again, 11.0, OWN) == "repeat"
    tr = tab.tracks[ICAO]
    assert len(tr.history) == 1
    assert tr.reports == 1
    assert tr.t == pytest.approx(9.5)
    assert tab.counts["repeat"] == 1


def test_the_same_report_re_sent_seconds_later_with_its_tslc_unchanged_is_a_repeat():
    """AP_ADSB re-sends the report it holds on every pass for up to 5 s, tslc
    as it arrived (0 from a MAVLink receiver or the Sagetech driver): dated by
    its tslc, a copy 4 s later would be a 4-s-old position taken as new."""
    tab = table()
    r = report(0.0, 1000.0, tslc=0)
    tab.ingest(r, 10.0, OWN)
    for t_rx in (11.0, 12.0, 14.0):
        assert tab.ingest(r, t_rx, OWN) == "repeat"
    tr = tab.tracks[ICAO]
    assert tr.t == pytest.approx(9.5) and tr.reports == 1
    np.testing.assert_allclose(tr.predict(14.0)[:2], [0.0, 1000.0 + 50.0 * 4.5], atol=1e-3)


def test_a_re_sent_report_is_a_repeat_though_the_datum_moved_its_altitude_since():
    """The link moves each report's altitude onto the ownship's datum, which
    changes with every pressure reading: a copy re-sent later is the same
    report as it came, and still a repeat."""
    from dataclasses import replace
    tab = table()
    r = report(0.0, 1000.0, tslc=0)
    assert tab.ingest(replace(r, alt=r.alt + 3.0, reported_alt=r.alt), 10.0, OWN) == "new"
    assert tab.ingest(replace(r, alt=r.alt + 3.4, reported_alt=r.alt), 12.0, OWN) == "repeat"
    assert tab.tracks[ICAO].reports == 1


def test_a_stationary_aircraft_heard_every_second_stays_fresh():
    tab = table(stale_s=5.0)
    holding = report(0.0, 500.0, AP.field_elevation + 1.0, speed=0.0)    # lined up on the runway, waiting
    for t_rx in range(1, 12):
        tab.ingest(holding, float(t_rx), OWN)                          # heard just now, every second
    assert tab.tracks[ICAO].t == pytest.approx(10.5)
    assert [tr.icao for tr in tab.fresh(11.0)] == [ICAO]


# -- refusals ------------------------------------------------------------------------------

def test_an_echo_of_the_ownship_is_refused_and_a_neighbour_is_not():
    """TIS-B or ADS-R sending the ownship back, or a transponder the autopilot
    does not know the address of: where the ownship is, flying as it flies."""
    tab = table()
    own, own_v = (1000.0, 2000.0, 700.0), (0.0, 50.0, 0.0)
    echo = report(1030.0, 2040.0, 705.0, icao=0x3C0001, course=0.0, speed=51.0)     # 50 m off, 1 s late
    assert tab.ingest(echo, 10.0, own, own_v) == "own_echo"
    assert tab.counts["own_echo"] == 1 and 0x3C0001 not in tab.tracks
    # forwarded again 4 s later as AP_ADSB does (tslc as it came), the ownship 200 m on by then
    assert tab.ingest(echo, 14.0, (1000.0, 2200.0, 700.0), own_v) == "own_echo"
    beside = report(1030.0, 2040.0, 705.0, icao=0x3C0002, course=math.pi / 2, speed=51.0)  # crossing it there
    assert tab.ingest(beside, 10.0, own, own_v) == "new"
    above = report(1000.0, 2000.0, 700.0 + 150.0, icao=0x3C0003, course=0.0, speed=50.0)   # 500 ft above
    assert tab.ingest(above, 10.0, own, own_v) == "new"
    # the ownship turning, its echo 2 s late: where it was then, going where it went then
    times = np.arange(0.0, 10.01, 0.1)
    heading = 0.12 * times                                   # ~7 deg/s, a 30-degree bank
    trail = (times, np.c_[1000.0 + 50.0 * np.cumsum(np.sin(heading)) * 0.1,
                          2000.0 + 50.0 * np.cumsum(np.cos(heading)) * 0.1, np.full_like(times, 700.0)])
    then = int(np.searchsorted(times, 8.0))
    late = report(trail[1][then, 0] + 20.0, trail[1][then, 1], 705.0, icao=0x3C0004, course=float(heading[then]),
                  speed=50.0)
    assert tab.ingest(late, 10.5, tuple(trail[1][-1]), (50 * math.sin(heading[-1]), 50 * math.cos(heading[-1]), 0),
                      trail) == "own_echo"
    # an aircraft in trail 6 s behind, at the same speed and height: where the ownship was 6 s ago, not an echo
    behind = int(np.searchsorted(times, 4.0))
    follower = report(trail[1][behind, 0], trail[1][behind, 1], 700.0, icao=0x3C0005, course=float(heading[behind]),
                      speed=50.0)
    assert tab.ingest(follower, 10.5, tuple(trail[1][-1]), (50 * math.sin(heading[-1]), 50 * math.cos(heading[-1]), 0),
                      trail) == "new"

@pytest.mark.parametrize("icao", [0, 0xFFFFFF + 1, -5])
def test_an_icao_outside_24_bits_is_refused(icao):
    tab = table()
    assert tab.ingest(report(icao=icao), 10.0, OWN) == "bad_icao"
    assert tab.tracks == {}
    assert tab.counts["bad_icao"] == 1


def test_the_largest_24_bit_icao_is_accepted():
    assert table().ingest(report(icao=0xFFFFFF), 10.0, OWN) == "new"


def test_our_own_icao_is_refused():
    tab = table(own_icao=ICAO)
    assert tab.ingest(report(icao=ICAO), 10.0, OWN) == "own_icao"
    assert tab.ingest(report(icao=ICAO + 1), 10.0, OWN) == "new"
    assert list(tab.tracks) == [ICAO + 1]


@pytest.mark.parametrize("flags", [FLAG_ALTITUDE | FLAG_HEADING | FLAG_VELOCITY,
                                   FLAG_COORDS | FLAG_HEADING | FLAG_VELOCITY, 0])
def test_a_report_without_valid_coordinates_and_altitude_is_refused(flags):
    tab = table()
    assert tab.ingest(report(flags=flags), 10.0, OWN) == "missing_flags"
    assert tab.tracks == {}


@pytest.mark.parametrize("field_name", ["lat", "lon", "alt", "groundspeed", "climb", "course"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_field_is_refused(field_name, bad):
    tab = table()
    assert tab.ingest(replace(report(), **{field_name: bad}), 10.0, OWN) == "not_finite"
    assert tab.tracks == {}


@pytest.mark.parametrize("lat, lon", [(95.0, -79.9), (-90.5, -79.9), (40.7, 181.0), (0.0, 0.0)])
def test_an_impossible_position_is_refused(lat, lon):
    tab = table()
    assert tab.ingest(replace(report(), lat=lat, lon=lon), 10.0, OWN) == "bad_position"


@pytest.mark.parametrize("alt", [-600.0, 15001.0])
def test_an_altitude_out_of_range_is_refused(alt):
    tab = table()
    assert tab.ingest(replace(report(), alt=alt), 10.0, OWN) == "bad_altitude"


@pytest.mark.parametrize("speed, climb", [(151.0, 0.0), (50.0, 41.0), (50.0, -41.0)])
def test_an_implausible_velocity_is_refused(speed, climb):
    tab = table()
    assert tab.ingest(report(speed=speed, climb=climb), 10.0, OWN) == "bad_velocity"


def test_a_report_heard_longer_ago_than_stale_s_is_refused():
    tab = table(stale_s=5.0)
    assert tab.ingest(report(tslc=6), 10.0, OWN) == "stale"
    assert tab.tracks == {}
    assert tab.ingest(report(tslc=5), 10.0, OWN) == "new"


def test_a_report_beyond_max_range_of_the_ownship_is_refused():
    tab = table(max_range_m=15000.0)
    own = np.array([5000.0, 0.0, 700.0])
    assert tab.ingest(report(-11000.0, 0.0, icao=1), 10.0, own) == "out_of_range"    # 16 km
    assert tab.ingest(report(-9000.0, 0.0, icao=2), 10.0, own) == "new"              # 14 km
    assert list(tab.tracks) == [2]


def test_every_refusal_is_counted_by_reason():
    tab = table(own_icao=0x111111)
    tab.ingest(report(icao=0), 1.0, OWN)
    tab.ingest(report(icao=0), 2.0, OWN)
    tab.ingest(report(icao=0x111111), 3.0, OWN)
    tab.ingest(report(flags=0), 4.0, OWN)
    tab.ingest(report(tslc=9), 5.0, OWN)
    assert tab.counts == {"bad_icao": 2, "own_icao": 1, "missing_flags": 1, "stale": 1}


# -- consistency with the track --------------------------------------------------------------

def test_a_teleporting_report_is_refused_as_a_jump_and_the_track_stays():
    tab = table()
    assert flying_north(tab, [10.0, 11.0, 12.0]) == ["new", "accepted", "accepted"]
    before = local(tab.tracks[ICAO]).copy()
    predicted = along(before, 0.0, 50.0, 1.0)
    far = (predicted[0] + 5000.0, predicted[1], predicted[2])
    assert tab.ingest(report(*far), 13.0, OWN) == "jump"
    tr = tab.tracks[ICAO]
    np.testing.assert_allclose(local(tr), before)
    assert tr.t == pytest.approx(11.5)
    assert len(tr.history) == 3


def test_two_consistent_reports_at_the_new_place_restart_the_track():
    tab = table()
    flying_north(tab, [10.0, 11.0, 12.0])
    predicted = along(local(tab.tracks[ICAO]), 0.0, 50.0, 1.0)
    far = (predicted[0] + 5000.0, predicted[1], predicted[2])
    assert tab.ingest(report(*far), 13.0, OWN) == "jump"
    nxt = along(far, 0.0, 50.0, 1.0)
    assert tab.ingest(report(*nxt), 14.0, OWN) == "restarted"
    tr = tab.tracks[ICAO]
    np.testing.assert_allclose(local(tr), nxt, atol=1e-3)
    assert tr.t == pytest.approx(13.5)
    assert len(tr.history) == 1                      # the old track's history is gone
    np.testing.assert_allclose(tr.velocity, [0.0, 50.0, 0.0], atol=1e-3)
    assert tab.counts["restarted"] == 1


def test_a_jump_not_confirmed_by_the_next_report_is_forgotten():
    tab = table()
    flying_north(tab, [10.0, 11.0, 12.0])
    last = local(tab.tracks[ICAO])
    far = (last[0] + 5000.0, last[1] + 50.0, last[2])
    assert tab.ingest(report(*far), 13.0, OWN) == "jump"
    assert tab.ingest(report(*along(last, 0.0, 50.0, 2.0)), 14.0, OWN) == "accepted"   # the track was right
    assert tab.tracks[ICAO].candidate is None
    # the teleport's place again: a new jump, not a confirmation of the forgotten one
    assert tab.ingest(report(far[0], far[1] + 100.0, far[2]), 15.0, OWN) == "jump"


def test_a_report_older_than_the_track_is_out_of_order():
    tab = table()
    tab.ingest(report(0.0, 1000.0), 20.0, OWN)                          # describes t = 19.5
    assert tab.ingest(report(0.0, 900.0, tslc=3), 20.0, OWN) == "out_of_order"   # t = 16.5
    tr = tab.tracks[ICAO]
    np.testing.assert_allclose(local(tr), [0.0, 1000.0, 700.0], atol=1e-3)
    assert tr.t == pytest.approx(19.5)
    assert tab.counts["out_of_order"] == 1


# -- timing and expiry ---------------------------------------------------------------------

@pytest.mark.parametrize("tslc", [0, 1, 4])
@pytest.mark.parametrize("bias", [0.5, 0.0])
def test_a_report_describes_receive_time_minus_tslc_minus_the_bias(tslc, bias):
    tab = table(tslc_bias_s=bias)
    tab.ingest(report(tslc=tslc), 100.0, OWN)
    assert tab.tracks[ICAO].t == pytest.approx(100.0 - tslc - bias)


def test_expire_drops_a_track_last_heard_more_than_drop_after_s_ago_and_counts_it():
    tab = table(stale_s=5.0, drop_after_s=10.0)
    tab.ingest(report(), 10.0, OWN)                 # t = 9.5
    tab.ingest(report(icao=0x000001, east=-500.0), 14.0, OWN)   # t = 13.5
    assert tab.expire(19.5) == []
    assert len(tab.fresh(19.6)) == 1
    assert tab.expire(19.6) == ["ABC123"]
    assert list(tab.tracks) == [0x000001]
    assert tab.counts["dropped_stale"] == 1


def test_a_target_forwarded_every_5_s_stays_in_the_picture_between_refreshes():
    tab = table(stale_s=5.0, drop_after_s=10.0)
    for k in range(6):                              # ArduPilot's long list: once every 5 s, 1 s old
        tab.ingest(report(north=2000.0 + 250.0 * k, tslc=1), 10.0 + 5 * k, OWN)
        for dt in range(5):
            assert tab.expire(10.0 + 5 * k + dt) == []
            assert len(tab.fresh(10.0 + 5 * k + dt)) == 1


def test_fresh_leaves_out_old_tracks_without_dropping_them():
    tab = table(stale_s=5.0, drop_after_s=10.0)
    tab.ingest(report(), 10.0, OWN)
    assert tab.fresh(20.0) == []
    assert ICAO in tab.tracks


# -- the picture: nearest, agents ----------------------------------------------------------

def six_targets(tab):
    """Six stationary targets north of the ownship, 1..6 km, fed in a shuffled order."""
    for i in (3, 0, 5, 1, 4, 2):
        tab.ingest(report(0.0, 1000.0 * (i + 1), speed=0.0, icao=0x100 + i), 10.0, OWN)


def test_nearest_returns_at_most_k_nearest_first_with_distances():
    tab = table()
    six_targets(tab)
    near = tab.nearest(10.0, OWN, 3)
    assert [tr.icao for tr, _ in near] == [0x100, 0x101, 0x102]
    np.testing.assert_allclose([d for _, d in near], [1000.0, 2000.0, 3000.0], atol=1e-2)
    assert len(tab.nearest(10.0, OWN)) == 6


def test_nearest_ranks_by_the_position_extrapolated_to_now():
    tab = table()
    tab.ingest(report(0.0, 2000.0, speed=0.0, icao=1), 10.0, OWN)                  # stays at 2 km
    tab.ingest(report(0.0, 2500.0, course=math.pi, speed=140.0, icao=2), 10.0, OWN)   # closing at 140 m/s
    assert [tr.icao for tr, _ in tab.nearest(9.5, OWN)] == [1, 2]
    near = tab.nearest(13.5, OWN)                   # 4 s later the second is 560 m nearer
    assert [tr.icao for tr, _ in near] == [2, 1]
    assert near[0][1] == pytest.approx(1940.0, abs=0.1)


@pytest.mark.parametrize("weight, expect", [(5.0, [2, 1]), (0.0, [1, 2])])
def test_nearest_weighs_height_so_an_overflight_does_not_push_a_level_threat_out(weight, expect):
    """0.6 km away but 2000 ft above (610 m; x5: 3.05 km), against 1.5 km
    away at the ownship's height: the level one is the threat."""
    tab = table(vertical_weight=weight)
    tab.ingest(report(0.0, 600.0, alt=700.0 + 610.0, speed=0.0, icao=1), 10.0, OWN)
    tab.ingest(report(0.0, 1500.0, alt=700.0, speed=0.0, icao=2), 10.0, OWN)
    near = tab.nearest(10.0, OWN)
    assert [tr.icao for tr, _ in near] == expect
    assert sorted(round(d) for _, d in near) == [600, 1500], "the distances reported stay horizontal"


def test_agents_are_the_config_nearest_aircraft_nearest_first():
    tab = table(nearest=4)
    six_targets(tab)
    agents = tab.agents(10.0, OWN, NO_WIND, "08")
    assert [a.id for a in agents] == ["000100", "000101", "000102", "000103"]
    assert all(a.goal == "08" for a in agents)


def ring(n, radius0=1000.0, step=60.0, seed=0):
    """n targets at distances radius0 + step * i on random bearings, in random order."""
    rng = np.random.default_rng(seed)
    out = []
    for i in rng.permutation(n):
        b = rng.uniform(0.0, 2 * math.pi)
        d = radius0 + step * i
        out.append((0x1000 + int(i), d, (d * math.sin(b), d * math.cos(b), 700.0)))
    return out


def test_a_full_table_keeps_max_tracks_and_they_are_the_nearest():
    tab = table(max_tracks=100)
    targets = ring(200)
    for icao, _, pos in targets:
        tab.ingest(report(*pos, icao=icao, speed=0.0), 10.0, OWN)
    assert len(tab.tracks) == 100
    nearest_100 = {icao for icao, d, _ in sorted(targets, key=lambda x: x[1])[:100]}
    assert set(tab.tracks) == nearest_100
    assert tab.counts["evicted"] + tab.counts["table_full"] == 100
    assert tab.counts["new"] == 100 + tab.counts["evicted"]


def test_a_nearer_new_target_evicts_the_farthest_and_a_farther_one_is_refused():
    tab = table(max_tracks=100)
    targets = sorted(ring(100), key=lambda x: x[1])
    for icao, _, pos in targets:
        tab.ingest(report(*pos, icao=icao, speed=0.0), 10.0, OWN)
    farthest = targets[-1][0]
    assert tab.ingest(report(0.0, 500.0, icao=0x9999, speed=0.0), 10.0, OWN) == "new"
    assert tab.counts["evicted"] == 1
    assert farthest not in tab.tracks and 0x9999 in tab.tracks
    assert len(tab.tracks) == 100
    assert tab.ingest(report(0.0, 14000.0, icao=0x8888, speed=0.0), 10.0, OWN) == "table_full"
    assert 0x8888 not in tab.tracks
    assert len(tab.tracks) == 100


def test_a_full_table_without_the_ownship_position_refuses_new_targets():
    tab = table(max_tracks=2)
    tab.ingest(report(0.0, 3000.0, icao=1), 10.0, None)
    tab.ingest(report(0.0, 4000.0, icao=2), 10.0, None)
    assert tab.ingest(report(0.0, 100.0, icao=3), 10.0, None) == "table_full"
    assert set(tab.tracks) == {1, 2}


def test_agent_state_is_extrapolated_to_now_along_the_ground_velocity():
    tab = table()
    start = (1000.0, 2000.0, 700.0)
    tab.ingest(report(*start, course=math.pi / 2, speed=50.0, climb=2.0), 10.0, OWN)   # t = 9.5
    (a,) = tab.agents(12.5, OWN, NO_WIND, "26")
    assert a.state.t == 12.5
    np.testing.assert_allclose(a.state.position, along(start, math.pi / 2, 50.0, 3.0, climb=2.0), atol=1e-3)
    assert a.state.climb_rate == pytest.approx(2.0)


@pytest.mark.parametrize("course_deg, wind, heading_deg, airspeed", [
    (90.0, (10.0, 0.0), 90.0, 40.0),                                    # tailwind
    (90.0, (-10.0, 0.0), 90.0, 60.0),                                   # headwind
    (0.0, (10.0, 0.0), math.degrees(math.atan2(-10.0, 50.0)) % 360, math.hypot(10.0, 50.0)),  # crosswind
])
def test_agent_heading_and_airspeed_are_air_relative(course_deg, wind, heading_deg, airspeed):
    tab = table()
    tab.ingest(report(course=math.radians(course_deg), speed=50.0), 10.0, OWN)
    a = tab.agent(tab.tracks[ICAO], 10.0, wind, "08")
    assert math.degrees(a.state.heading) == pytest.approx(heading_deg, abs=1e-6)
    assert a.state.airspeed == pytest.approx(airspeed, rel=1e-6)


def test_agent_airspeed_includes_the_climb():
    tab = table()
    tab.ingest(report(course=0.0, speed=40.0, climb=9.0), 10.0, OWN)
    a = tab.agent(tab.tracks[ICAO], 10.0, NO_WIND, "08")
    assert a.state.airspeed == pytest.approx(math.hypot(40.0, 9.0))


def test_agent_history_is_1hz_ending_at_the_extrapolated_position():
    tab = table()
    flying_north(tab, [float(k) for k in range(1, 11)])          # t = 0.5 .. 9.5
    a = tab.agent(tab.tracks[ICAO], 11.8, NO_WIND, "08")
    h = a.history
    np.testing.assert_allclose(h[-1], a.state.position)
    assert len(h) == 12                                          # 0.8, 1.8, ..., 10.8 and now
    steps = np.diff(h, axis=0)
    np.testing.assert_allclose(steps, np.tile([0.0, 50.0, 0.0], (len(steps), 1)), atol=1e-3)
    np.testing.assert_allclose(h[0], [0.0, 1000.0 + 50.0 * 0.3, 700.0], atol=1e-3)   # at t = 0.8


@pytest.mark.parametrize("agl, speed, airborne", [
    (10.0, 10.0, False),        # rolling out
    (10.0, 35.0, True),         # flaring: fast
    (200.0, 10.0, True),        # slow but high (a report's speed over the ground in a headwind)
])
def test_an_aircraft_slow_and_near_field_elevation_is_on_the_ground(agl, speed, airborne):
    tab = table()
    tab.ingest(report(0.0, 500.0, AP.field_elevation + agl, speed=speed), 10.0, OWN)
    assert tab.agent(tab.tracks[ICAO], 10.0, NO_WIND, "08").airborne is airborne


def test_without_velocity_flags_the_velocity_comes_from_successive_reports():
    tab = table()
    tab.ingest(report(0.0, 1000.0, 700.0, flags=POSITION_ONLY, course=2.0, speed=99.0), 10.0, OWN)
    np.testing.assert_allclose(tab.tracks[ICAO].velocity, [0.0, 0.0, 0.0])
    assert tab.ingest(report(30.0, 1040.0, 703.0, flags=POSITION_ONLY), 12.0, OWN) == "accepted"
    np.testing.assert_allclose(tab.tracks[ICAO].velocity, [15.0, 20.0, 1.5], atol=1e-3)


def test_without_velocity_flags_a_100mps_target_refreshed_every_5s_is_not_a_jump():
    tab = table()
    tab.ingest(report(0.0, 1000.0, flags=POSITION_ONLY), 10.0, OWN)
    assert tab.ingest(report(0.0, 1500.0, flags=POSITION_ONLY), 15.0, OWN) == "accepted"


def test_without_the_vertical_velocity_flag_the_climb_is_not_believed():
    tab = table()
    tab.ingest(report(climb=5.0, flags=FLAG_COORDS | FLAG_ALTITUDE | FLAG_HEADING | FLAG_VELOCITY), 10.0, OWN)
    v = tab.tracks[ICAO].velocity
    np.testing.assert_allclose(v, [0.0, 50.0, 0.0], atol=1e-9)


# -- the two ways reports arrive -------------------------------------------------------------

N_TARGETS, SPEED, SECONDS = 25, 50.0, 30
# when, within its second, each target is heard: the table times a report at the
# middle of its tslc second, so its error is (age fraction - 0.5) s, here at most
# 0.4 s: 20 m at 50 m/s
PHASES = np.linspace(0.1, 0.9, N_TARGETS)


def truth(i, t):
    """Target i: on a 5-km circle at t = 0, flying straight on its own course."""
    b = 2 * math.pi * i / N_TARGETS
    start = (5000.0 * math.sin(b), 5000.0 * math.cos(b), 600.0 + 20.0 * i)
    return along(start, b + 2.0, SPEED, t), b + 2.0


def forward(refresh_s):
    """Each target heard every `refresh_s` seconds; every second its latest
    report is sent (again) with tslc = whole seconds since it was heard."""
    tab = table(max_tracks=100, nearest=4)
    for t_rx in range(1, SECONDS + 1):
        for i in range(N_TARGETS):
            k = math.floor((t_rx - PHASES[i]) / refresh_s)
            if k < 0:
                continue
            heard = PHASES[i] + k * refresh_s
            pos, course = truth(i, heard)
            tab.ingest(report(*pos, icao=0x200 + i, course=course % (2 * math.pi), speed=SPEED,
                              tslc=math.floor(t_rx - heard)), float(t_rx), OWN)
        assert tab.expire(float(t_rx)) == [], f"a target dropped as stale at {t_rx} s"
    return tab


@pytest.mark.parametrize("refresh_s", [5, 1], ids=["ardupilot_every_5s", "receiver_1hz"])
def test_forwarded_traffic_is_all_tracked_and_extrapolated_to_the_truth(refresh_s):
    tab = forward(refresh_s)
    now = float(SECONDS)
    assert len(tab.tracks) == N_TARGETS
    assert len(tab.fresh(now)) == N_TARGETS
    assert tab.counts["stale"] == 0 and tab.counts["dropped_stale"] == 0
    assert tab.counts["jump"] == 0 and tab.counts["out_of_order"] == 0
    if refresh_s == 5:
        assert tab.counts["repeat"] > 0          # the same report re-sent with tslc 1..4
    for i in range(N_TARGETS):
        a = tab.agent(tab.tracks[0x200 + i], now, NO_WIND, "08")
        err = np.linalg.norm(a.state.position - np.array(truth(i, now)[0]))
        assert err <= 20.0 + 1e-6, f"target {i}: {err:.1f} m from the truth"
        steps = np.linalg.norm(np.diff(a.history, axis=0), axis=1)
        np.testing.assert_allclose(steps, SPEED, atol=1e-3)     # 1-Hz points, straight at 50 m/s


def test_agents_put_airborne_aircraft_before_those_on_the_runway():
    """An aircraft rolling out near the ownship must not push an airborne one,
    farther away, out of the planner's nearest few."""
    tab = table(nearest=2)
    rw = AP.runway("26")
    for k in range(3):                     # three on the runway, slow, near
        e, n = rw.from_runway(200.0 + 100 * k, 0.0)
        tab.ingest(report(float(e), float(n), AP.field_elevation + 2.0, icao=0x100 + k, speed=8.0), 0.0)
    tab.ingest(report(3000.0, 3000.0, AP.field_elevation + 300.0, icao=0x200), 0.0)   # airborne, farther
    own = (0.0, 0.0, AP.field_elevation + 300.0)
    agents = tab.agents(0.0, own, NO_WIND, "26")
    assert len(agents) == 2 and agents[0].id == "000200" and agents[0].airborne
    assert not agents[1].airborne
    assert len(tab.agents(0.0, own, NO_WIND, "26", nearest=None)) == 4
