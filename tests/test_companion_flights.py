"""Headless CI flights of the companion app against the SITL, each a named
flight: the companion process (`companion run`) flies the ownship over
loopback MAVLink among the scenario's traffic, seen only as ADS-B. Each
asserts the landing (or the expected standby), no loss of separation at
0.2 km and no NMAC (the SITL's truth), ACKed commands, and the state
changes in the companion's log."""
from __future__ import annotations

import json
import math
import random
import signal
import subprocess
import time

import pytest

from companion.link.mavlink import ML, PLANE_MODES
from companion_harness import Aircraft, Flight, Scenario
from sitl.mavlink.relay import UdpRelay
from sitl_harness import free_udp_port, fuzz_frames, start_mavproxy, stop_mavproxy

pytestmark = pytest.mark.slow


@pytest.fixture(scope="session")
def costmap_file(tmp_path_factory, costmap):
    path = tmp_path_factory.mktemp("costmap") / "costmap.npz"
    costmap.save(path)
    return path


def fly(tmp_path, costmap_file, scenario, **kw):
    f = Flight(tmp_path, scenario, costmap_file, **kw)
    f.start()
    return f


def test_a_default_scenario(tmp_path, costmap_file):
    """The SITL's default scenario: 5 nm east-north-east at 3000 ft, two
    pattern-pilot arrivals from the south-west and the north."""
    f = fly(tmp_path, costmap_file, Scenario(traffic=[
        Aircraft("T1", "pattern", 230, 5, 2800, 95), Aircraft("T2", "pattern", 350, 4.5, 3200, 95)]))
    r = f.finish()
    r.assert_landed_safely()
    r.assert_commands_acked()
    r.assert_flew_to_landing()
    assert r.companion["failsafes"] == 0 and r.companion["fallbacks"] == 0
    assert r.companion["traffic"].get("new", 0) == 2, "both traffic aircraft tracked"
    assert len(r.of_type("decision")) >= 5


def test_b_traffic_converging_on_the_downwind_from_two_sides(tmp_path, costmap_file):
    """Runway 26, left traffic (downwind south of the field): one arrival on
    the 45 from the south-east, one crossing midfield from the north, both
    timed for the downwind the ownship joins from the east. A 1030-hPa day,
    the traffic's transponders giving pressure altitudes (~140 m below their
    MSL altitude) and the geoid 34 m below the ellipsoid: the companion sees
    the traffic at its true altitude."""
    f = fly(tmp_path, costmap_file, Scenario(
        own_spawn=(100, 4.0, 2800), atmosphere="qnh_hpa = 1030\ngeoid_m = -34",
        adsb="rate_hz = 1.0\nposition_noise_m = 5.0\naltitude_noise_m = 3.0\nlatency_s = 0.5\ndropout = 0.05\n"
             'altitude = "pressure"',
        traffic=[Aircraft("T1", "pattern", 150, 3.5, 2600, 90), Aircraft("T2", "pattern", 10, 3.5, 3000, 90)]))
    r = f.finish()
    r.assert_landed_safely()
    r.assert_commands_acked()
    r.assert_flew_to_landing()
    truth = {}
    for row in (tmp_path / "sitl" / "trajectory.csv").read_text().splitlines()[1:]:
        c = row.split(",")
        truth[(int(c[0]), c[1])] = float(c[4])
    from sitl.mavlink.adsb import icao_for
    names = {f"{icao_for(n):06X}": n for n in ("T1", "T2")}
    errors = []
    for d in r.of_type("decision"):
        for other in d["scene"]["agents"][1:]:
            t, alt = other["state"][0], other["state"][3]
            when = (int(round(t)), names.get(other["id"]))
            if when in truth and other["airborne"]:
                errors.append(abs(alt - truth[when]))
    assert errors, "traffic in the decisions' scenes"
    assert max(errors) < 40.0, f"traffic altitudes off by up to {max(errors):.0f} m (a pressure altitude taken as MSL)"


def test_c_opposite_direction_aircraft_on_final(tmp_path, costmap_file):
    """A pilot landing straight in on runway 08 while the wind favours 26:
    head-on on the same centreline."""
    f = fly(tmp_path, costmap_file, Scenario(own_spawn=(80, 4.0, 2500), traffic=[
        Aircraft("T1", "pattern", 245, 4.0, 2200, 85, runway="08", entry="straight_in")]))
    r = f.finish()
    r.assert_landed_safely()
    r.assert_commands_acked()
    r.assert_flew_to_landing()


def test_d_wind_favouring_runway_08(tmp_path, costmap_file):
    f = fly(tmp_path, costmap_file, Scenario(wind='from_deg = 80\nspeed_kt = 10\nturbulence = "light"',
                                             traffic=[Aircraft("T1", "pattern", 300, 4.5, 2800, 95)]))
    r = f.finish()
    r.assert_landed_safely()
    r.assert_commands_acked()
    assert r.companion["runway"] == "08" and r.sitl["runway"] == "08"
    r.assert_flew_to_landing()


def test_e_degraded_adsb(tmp_path, costmap_file):
    """ADS-B as a poor receiver and a busy autopilot give it: 30 m position
    noise, 1.5 s latency, a fifth of the squitters lost, each target
    refreshed only every 5 s; and the ownship's own echo (TIS-B) among them,
    under another address."""
    f = fly(tmp_path, costmap_file, Scenario(
        adsb="rate_hz = 0.2\nposition_noise_m = 30.0\naltitude_noise_m = 10.0\nlatency_s = 1.5\ndropout = 0.2\n"
             "own_echo = true",
        traffic=[Aircraft("T1", "pattern", 230, 5, 2800, 95), Aircraft("T2", "pattern", 350, 4.5, 3200, 95)]))
    r = f.finish()
    r.assert_landed_safely()
    r.assert_commands_acked()
    r.assert_flew_to_landing()
    tr = r.companion["traffic"]
    assert tr.get("new", 0) >= 2 and tr.get("new", 0) <= 2 + tr.get("dropped_stale", 0), tr
    assert tr.get("own_echo", 0) > 10, "the echo refused, never a track"


def test_f_through_headless_mavproxy(tmp_path, costmap_file, monkeypatch):
    """The companion behind MAVProxy (a ground station's router we did not
    write): every message and command goes through it."""
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("MPLCONFIGDIR", str(home / ".mpl"))
    f = Flight(tmp_path, Scenario(traffic=[Aircraft("T1", "pattern", 230, 5, 2800, 95)]), costmap_file)
    port = free_udp_port()
    f.via(port)
    mp = start_mavproxy([f"--master=udpin:127.0.0.1:{port}", "--daemon", "--no-state",
                         f"--out=udp:127.0.0.1:{f.companion_port}"],
                        tmp_path, stdin=subprocess.DEVNULL, stdout=(tmp_path / "mavproxy.out").open("w"),
                        stderr=subprocess.STDOUT)
    try:
        f.start()
        r = f.finish()
    finally:
        stop_mavproxy(mp)
    r.assert_landed_safely()
    r.assert_commands_acked()
    r.assert_flew_to_landing()
    assert r.own["mavlink"]["results"].get("ACCEPTED", 0) > 100, "the commands crossed MAVProxy"


def test_g_link_cut_for_6_s_mid_flight(tmp_path, costmap_file):
    """Six seconds (wall) of silence both ways while flying: lockstep lets
    the silent companion go after 2 s and the vehicle flies on (at 16x real
    time, 64 vehicle seconds) through the rest, as 10 s at 8x did; the
    companion fails safe, the vehicle's guided watchdog
    holds it in LOITER, and when the link is back the sim waits for the
    companion again, which resumes and lands. (Lockstep keeps a slow
    machine's decisions on time in vehicle seconds.)"""
    f = Flight(tmp_path, Scenario(own_spawn=(70, 3.0, 2500), traffic=[Aircraft("T1", "pattern", 230, 4, 2800, 95)]),
               costmap_file, pace=("--speedup", "16", "--lockstep", "--lockstep-timeout", "2"))
    relay = UdpRelay(free_udp_port(), f.companion_port).start()
    f.via(relay.listen_port)
    try:
        f.start()
        f.wait_for("three decisions", lambda r: r["type"] == "decision" and r["t"] >= 40)
        relay.cut(6.0)
        f.wait_for("failsafe", lambda r: r["type"] == "failsafe" and r["active"], timeout=30)
        f.wait_for("back to FLYING", lambda r: r["type"] == "state" and r["from"] == "FAILSAFE"
                   and r["to"] == "FLYING", timeout=60)
        r = f.finish()
        stats = relay.stats
    finally:
        relay.stop()
    r.assert_landed_safely()
    assert stats.dropped_to_companion > 50 and stats.dropped_to_vehicle >= 2
    # one cut: its failsafe, and at most a second one while the positions come back after the heartbeats
    assert 1 <= r.companion["failsafes"] <= 2 and "STANDBY" not in r.states(), r.states()
    assert r.own["mavlink"]["watchdog_trips"] == 1, "the vehicle held in LOITER meanwhile"
    # let go during the cut (and maybe once more, after the companion ended), waited for again once
    assert r.own["mavlink"]["lockstep_released"] >= 1 and r.own["mavlink"]["lockstep_rejoined"] == 1
    r.assert_flew_to_landing(between=("FAILSAFE",))
    back = [x for x in r.of_type("state") if x["from"] == "FAILSAFE"][0]
    assert "LOITER" in back["why"], back
    assert r.companion["commands"]["results"].get("DO_SET_MODE ACCEPTED", 0) >= 2   # GUIDED again, then AUTO


def _gcs_mode(mode: str) -> bytes:
    """A ground station's DO_SET_MODE (system 255, component 190)."""
    class Sink:
        def write(self, b):
            self.data = bytes(b)
    sink = Sink()
    mav = ML.MAVLink(sink, srcSystem=255, srcComponent=ML.MAV_COMP_ID_MISSIONPLANNER)
    mav.command_long_send(1, 1, ML.MAV_CMD_DO_SET_MODE, 0, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                          PLANE_MODES[mode], 0, 0, 0, 0, 0)
    return sink.data


def test_p_the_gps_lost_for_20_s_mid_flight(tmp_path, costmap_file):
    """The GPS lost for 20 s: the autopilot keeps sending its last position
    with fresh times, its EKF reports no absolute position. The companion
    takes the ownship as stale (failsafe: no commands on a position it cannot
    trust; the aircraft flies its last targets), and flies on when the GPS is
    back."""
    f = fly(tmp_path, costmap_file, Scenario(
        own_spawn=(70, 3.5, 2600), traffic=[Aircraft("T1", "pattern", 230, 4, 2800, 95)],
        adsb="rate_hz = 1.0\n[mavlink]\ngps_loss_s = [120, 20]"))
    r = f.finish()
    r.assert_landed_safely()
    r.assert_flew_to_landing(between=("FAILSAFE",))
    fs = [x for x in r.of_type("failsafe") if x["active"]]
    assert fs and 120 <= fs[0]["t"] <= 124 and "ownship" in fs[0]["what"], fs
    back = [x for x in r.of_type("state") if x["from"] == "FAILSAFE"][0]
    assert 140 <= back["t"] <= 144, back


def test_h_pilot_switches_to_loiter_and_back(tmp_path, costmap_file):
    """A pilot takes over (LOITER) mid-flight: the companion stands by and
    commands nothing; the pilot hands back (GUIDED): it re-engages with a
    new pattern and lands."""
    f = Flight(tmp_path, Scenario(traffic=[Aircraft("T1", "pattern", 230, 5, 2800, 95)]), costmap_file)
    relay = UdpRelay(free_udp_port(), f.companion_port).start()
    f.via(relay.listen_port)
    try:
        f.start()
        f.wait_vehicle_time(60)
        assert relay.inject_to_vehicle(_gcs_mode("LOITER"))
        standby = f.wait_for("STANDBY", lambda r: r["type"] == "state" and r["to"] == "STANDBY")
        f.wait_vehicle_time(standby["t"] + 40)
        assert relay.inject_to_vehicle(_gcs_mode("GUIDED"))
        back = f.wait_for("re-engaged", lambda r: r["type"] == "state" and r["from"] == "STANDBY")
        r = f.finish()
    finally:
        relay.stop()
    r.assert_landed_safely()
    r.assert_flew_to_landing(between=("STANDBY",))
    assert "LOITER" in standby["why"] and "not by the companion" in standby["why"]
    assert "re-engaged" in back["why"]
    # nothing commanded while standing by, and GUIDED was never taken back by the companion
    decisions = [d["t"] for d in r.of_type("decision")]
    assert not any(standby["t"] < t < back["t"] for t in decisions)
    handed_back = [m for m in r.of_type("mode") if m["to"] == "GUIDED" and m["t"] >= standby["t"]][0]
    assert handed_back["by"] == "vehicle" and handed_back["t"] == back["t"]



class _Frames:
    """MAVLink frames as the vehicle (system 1, component 1) would send them,
    or another component."""

    def __init__(self, system=1, component=1):
        self.out = []
        self.mav = ML.MAVLink(self, srcSystem=system, srcComponent=component)

    def write(self, data):
        self.out.append(bytes(data))

    def adsb(self, icao, lat, lon, alt_m, tslc=0, callsign=b"HOSTILE"):
        self.mav.adsb_vehicle_send(icao, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                   ML.ADSB_ALTITUDE_TYPE_GEOMETRIC, int(alt_m * 1000), 9000, 5000, 0, callsign,
                                   1, tslc, 0x1FF, 1200)
        return self.out.pop()


def _inject(relay, frames, burst=200, to="companion"):
    send = relay.inject_to_companion if to == "companion" else relay.inject_to_vehicle
    for k, f in enumerate(frames):
        send(f)
        if k % burst == burst - 1:
            time.sleep(0.02)            # bursts a socket buffer can hold


FUZZED = 100_000


def test_i_a_hundred_thousand_fuzzed_frames_each_way_mid_flight(tmp_path, costmap_file):
    """Random bytes, bit-flipped and truncated frames and garbage behind
    valid headers, 100,000 of them at the companion's link (made from the
    vehicle's frames) and 100,000 at the SITL's endpoint (made from the
    companion's), interleaved with a flight: none a crash, each counted as
    malformed or unknown, and the flight goes on to land. (Paced at 16x in
    lockstep, so that all of it arrives while the aircraft flies.)"""
    f = Flight(tmp_path, Scenario(traffic=[Aircraft("T1", "pattern", 230, 5, 2800, 95)]), costmap_file,
               pace=("--speedup", "16", "--lockstep"))
    relay = UdpRelay(free_udp_port(), f.companion_port).start()
    f.via(relay.listen_port)
    v = _Frames()
    v.mav.heartbeat_send(ML.MAV_TYPE_FIXED_WING, ML.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 15, ML.MAV_STATE_ACTIVE)
    v.mav.global_position_int_send(1000, 407765890, -799510200, 600000, 300000, 100, 100, 0, 9000)
    v.mav.attitude_send(1000, 0.1, 0.05, 1.0, 0.0, 0.0, 0.0)
    c = _Frames(system=1, component=ML.MAV_COMP_ID_ONBOARD_COMPUTER)
    c.mav.heartbeat_send(ML.MAV_TYPE_ONBOARD_CONTROLLER, ML.MAV_AUTOPILOT_INVALID, 0, 0, ML.MAV_STATE_ACTIVE)
    c.mav.command_int_send(1, 1, ML.MAV_FRAME_GLOBAL, ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 0, 40.0,
                           0, 0, 0, 0, 0)
    c.mav.command_long_send(1, 1, ML.MAV_CMD_DO_SET_MODE, 0, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PLANE_MODES["GUIDED"], 0, 0, 0, 0, 0)
    rng = random.Random(11)
    to_companion, to_vehicle = fuzz_frames(rng, v.out, FUZZED), fuzz_frames(rng, c.out, FUZZED)
    try:
        f.start()
        for k in range(0, FUZZED, 5000):          # the two streams interleaved, a block every 20 vehicle s
            f.wait_vehicle_time(60 + 20 * k / 5000)
            _inject(relay, to_companion[k:k + 5000])
            _inject(relay, to_vehicle[k:k + 5000], to="vehicle")
        last_block_t = f.vehicle_time()
        r = f.finish()
        stats = relay.stats
    finally:
        relay.stop()
    assert stats.injected_to_companion == FUZZED and stats.injected_to_vehicle == FUZZED
    assert last_block_t < r.of_type("state")[-1]["t"], "all of it sent before the landing"
    r.assert_landed_safely()
    r.assert_flew_to_landing()
    link, endpoint = r.companion["link"], r.own["mavlink"]
    assert link.get("bad_frames", 0) + link.get("unknown_messages", 0) >= 0.9 * FUZZED, link
    assert endpoint["bad_frames"] + endpoint["unknown_messages"] >= 0.9 * FUZZED, endpoint
    assert "Traceback" not in (tmp_path / "companion.out").read_text() + (tmp_path / "sitl.out").read_text()


def test_j_hostile_adsb_is_refused_and_counted(tmp_path, costmap_file):
    """Mid-flight: a crowd of 120 targets into a table of 50, addresses
    beyond 24 bits, our own address on top of the field, stale reports, a
    target that teleports, NaN and out-of-range telemetry: each refused or
    bounded, counted in the summary, and the flight lands. (The crowd is far
    west, out of the way: the test is about the picture, not about dodging.)"""
    from companion.airspace.airport import load_airport
    from companion.config import params_path
    frame = load_airport().frame
    config = tmp_path / "companion.toml"
    config.write_text(params_path("companion.toml").read_text()
                      .replace("max_range_m = 15000", "max_range_m = 40000")
                      .replace("max_tracks = 100", "max_tracks = 50"))
    f = Flight(tmp_path, Scenario(traffic=[Aircraft("T1", "pattern", 230, 5, 2800, 95)]), costmap_file,
               config=config)
    relay = UdpRelay(free_udp_port(), f.companion_port).start()
    f.via(relay.listen_port)
    v = _Frames()
    # the teleport: heard 3 s ago here, and just now 4 km away (sent together, their tslc tells the times)
    frames = [v.adsb(0x400001, *frame.to_geodetic(-15000.0, 0.0, 1500.0), tslc=3),
              v.adsb(0x400001, *frame.to_geodetic(-15000.0, 4000.0, 1500.0), tslc=0)]
    for i in range(120):                                   # a crowd, 14-16 km west
        frames.append(v.adsb(0x300000 + i, *frame.to_geodetic(-14000.0 - 17 * i, -3000.0 + 50 * i, 1500.0)))
    for i in range(20):
        frames.append(v.adsb(0x1000000 + i, *frame.to_geodetic(-15000.0, 0.0, 1500.0)))  # > 24 bits
        frames.append(v.adsb(0xA1B2C3, *frame.to_geodetic(0.0, 0.0, 700.0)))           # our own address
        frames.append(v.adsb(0x500000 + i, *frame.to_geodetic(-15000.0, 0.0, 1500.0), tslc=9))   # stale
    for _ in range(10):
        v.mav.attitude_send(60000, float("nan"), 0.0, 1.0, 0.0, 0.0, 0.0)
        v.mav.vfr_hud_send(float("nan"), 40.0, 90, 50, 700.0, 0.0)
        v.mav.global_position_int_send(60000, 950000000, -799510200, 600000, 300000, 0, 0, 0, 9000)
    frames += v.out
    try:
        f.start()
        f.wait_vehicle_time(60)
        _inject(relay, frames)
        r = f.finish()
    finally:
        relay.stop()
    r.assert_landed_safely()
    r.assert_flew_to_landing()
    tr, link = r.companion["traffic"], r.companion["link"]
    assert tr["bad_icao"] == 20 and tr["own_icao"] == 20 and tr["stale"] == 20, tr
    assert tr["jump"] >= 1, tr
    # 50 tracks at most: the rest of the crowd refused for room (or taking a farther one's place)
    assert tr.get("table_full", 0) + tr.get("evicted", 0) >= 70, tr
    assert link.get("bad_values", 0) >= 30, link
    status = [s for s in r.of_type("status") if s["t"] > 60]
    assert max(s["tracks"] for s in status) <= 50
    assert status[-1]["traffic_refused"]["bad_icao"] == 20, "the refusals are in the log as they happen"


def test_k_the_same_flight_whichever_process_starts_first(tmp_path, costmap_file):
    """Lockstep makes a flight repeatable only if its first second is: the
    companion started 3 s before the SITL, and the SITL 3 s before the
    companion (it waits for the first heartbeat, streaming meanwhile), make
    the same decisions at the same vehicle seconds over the first 200 s."""
    scenario = Scenario(traffic=[Aircraft("T1", "pattern", 230, 5, 2800, 95)])
    flown = []
    for first in ("companion", "sitl"):
        f = Flight(tmp_path / first, scenario, costmap_file)
        (tmp_path / first).mkdir()
        f.start(first=first, head_start_s=3.0)
        try:
            f.wait_vehicle_time(200)
        finally:
            f.stop()
        decisions = [(r["t"], r["action"], r["digest"]) for r in f.records()
                     if r["type"] == "decision" and r["t"] <= 180]
        engaged = [r["t"] for r in f.records() if r["type"] == "state" and r["to"] == "FLYING"]
        flown.append((engaged[:1], decisions))
    assert len(flown[0][1]) >= 9, flown[0]
    assert flown[0] == flown[1], "the first seconds depended on which process started first"


# the bad-link flight runs free at 8x real time: link delays are scaled to vehicle time. Not faster: the
# companion's decisions take wall time; at 16x under the suite's load they came ~5 vehicle seconds late
# (one every 24.6 s, not 20.8) and that flight ran out of time after five unstabilised approaches
SPEEDUP = 8


def _flight_through(tmp_path, costmap_file, impairment):
    from sitl.mavlink.relay import Impairment  # noqa: F401  (the type of `impairment`)
    f = Flight(tmp_path, Scenario(own_spawn=(70, 3.0, 2500), traffic=[Aircraft("T1", "pattern", 230, 4, 2800, 95)]),
               costmap_file, pace=("--speedup", str(SPEEDUP)))
    relay = UdpRelay(free_udp_port(), f.companion_port).start()
    relay.impair(impairment)
    f.via(relay.listen_port)
    try:
        f.start()
        r = f.finish()
        stats = relay.stats
    finally:
        relay.stop()
    return r, stats


def test_l_thirty_percent_loss_and_half_a_second_of_delay_each_way(tmp_path, costmap_file):
    """Three datagrams in ten lost, and 0.5 s (vehicle time) of delay with
    0.1 s of jitter, both ways, the whole flight (harsher than 10 % loss, or
    the delay, alone): ACKs go missing and are retried, a mode change or the
    handover's landing item is asked for again, positions arrive late and
    out of order; it lands, no loss of separation."""
    from sitl.mavlink.relay import Impairment
    r, stats = _flight_through(tmp_path, costmap_file, Impairment(loss=0.30, delay_s=0.5 / SPEEDUP,
                                                                  jitter_s=0.1 / SPEEDUP, seed=11))
    r.assert_landed_safely()
    r.assert_flew_to_landing()
    for way in ("to_companion", "to_vehicle"):
        lost, sent = getattr(stats, f"lost_{way}"), getattr(stats, f"forwarded_{way}")
        assert lost > 50 and 0.2 < lost / (lost + sent) < 0.4, (way, stats)
    assert stats.delayed > 1000, stats
    commands = r.companion["commands"]
    assert sum(commands["sent"].values()) > sum(commands["results"].values()), \
        "some commands went unanswered the first time and were sent again"


def test_m_companion_killed_mid_flight_and_started_again(tmp_path, costmap_file):
    """kill -9 of the companion mid-flight: the vehicle's guided watchdog
    holds it in LOITER (the SITL flies on at 20x once lockstep lets the dead
    companion go); a new companion process on the same link finds the
    killed one's unfinished log folder beside its own, checks that the
    vehicle's clock carried on from it, asks for GUIDED again, flies on to
    the same runway and lands. The killed process's records are whole up to
    the kill."""
    from companion_harness import read_records
    f = Flight(tmp_path, Scenario(own_spawn=(70, 3.0, 2500), traffic=[Aircraft("T1", "pattern", 230, 4, 2800, 95)]),
               costmap_file, pace=("--speedup", "20", "--lockstep", "--lockstep-timeout", "2"))
    first = f.log_dir = tmp_path / "logs" / "first"
    f.start()
    f.wait_for("five decisions", lambda r: r["type"] == "decision" and r["t"] >= 80)
    f.companion.send_signal(signal.SIGKILL)
    f.companion.wait(10)
    end = time.monotonic() + 60      # the SITL flies on; its 5-s watchdog trips (both clocks)
    while "in GUIDED: LOITER" not in (tmp_path / "sitl.out").read_text():
        assert time.monotonic() < end, "the vehicle's guided watchdog never tripped"
        time.sleep(0.1)
    f.restart_companion(tmp_path / "logs" / "second")
    r = f.finish()

    lines = (first / "decisions.jsonl").read_text().splitlines()
    killed = [json.loads(line) for line in lines]            # every line whole
    assert not (first / "summary.json").exists() and killed[-1]["type"] != "summary"
    decisions = [x for x in killed if x["type"] == "decision"]
    assert len(decisions) >= 5 and [x["t"] for x in decisions] == sorted(x["t"] for x in decisions)
    runway = [x["runway"] for x in killed if x["type"] == "reference"][0]

    r.assert_landed_safely()
    assert r.own["mavlink"]["watchdog_trips"] == 1, "the vehicle held itself in LOITER while no companion ran"
    restart = r.of_type("restart")
    assert len(restart) == 1 and restart[0]["action"] == "resume" and restart[0]["mode"] == "LOITER", restart
    assert restart[0]["previous"] == str(first) and restart[0]["t"] > decisions[-1]["t"]
    assert r.records[0]["after_crash_of"] == str(first)
    assert [x["runway"] for x in r.of_type("reference")] == [runway], "the runway the killed process flew to"
    assert [x for x in r.of_type("mode") if x["to"] == "GUIDED"][0]["by"] == "companion"
    assert r.states()[:2] == ["WAITING", "FLYING"] and r.states()[-1] == "LANDED"
    assert r.companion["failsafes"] == 0
    assert read_records(first) == killed


def test_n_a_crowded_sky_of_a_hundred_aircraft(tmp_path, costmap_file):
    """A hundred aircraft holding 3-10 nm out, 4000-8000 ft, beside the two
    pattern arrivals, all heard as ADS-B the way ArduPilot forwards it (one
    target a message, so each refreshed only every few seconds): the table
    holds more than fifty at a time, the planner gets the nearest four by a
    distance that weighs height, targets still go out every vehicle
    second, no decision overruns its deadline, and it lands."""
    # a hundred aircraft in the SITL and the companion's table slow the flight to ~4x real time:
    # the wall limit is the guard against a hung flight, set for a flight with a go-around
    f = fly(tmp_path, costmap_file, Scenario(crowd="aircraft = 100", own_spawn=(100, 4.0, 2800), traffic=[
        Aircraft("T1", "pattern", 230, 5, 2800, 95), Aircraft("T2", "pattern", 350, 4.5, 3200, 95)]),
        max_wall_s=900.0)
    r = f.finish()
    r.assert_landed_safely()
    r.assert_flew_to_landing()
    assert r.sitl["crowd_aircraft"] == 100 and r.own["crowd"]["nmac_s"] == 0
    status = r.of_type("status")
    assert max(s["tracks"] for s in status) > 50, "a crowded table"
    scenes = [len(d["scene"]["agents"]) for d in r.of_type("decision")]
    assert max(scenes) == 5 and scenes.count(5) > len(scenes) // 2, "the ownship and its nearest four"
    assert r.companion["fallbacks"] == 0, "every decision within its deadline"
    flying = next(t for t, _, to, _ in r.companion["states"] if to == "LANDING") - \
        next(t for t, _, to, _ in r.companion["states"] if to == "FLYING")
    assert r.companion["commands"]["sent"]["GUIDED_CHANGE_HEADING"] >= flying, "targets every second"


def test_o_a_person_flies_a_traffic_aircraft_from_mavproxy(tmp_path, costmap_file, monkeypatch):
    """A person in the loop (docs/sitl.md, "A person in the loop"): MAVProxy on the
    traffic aircraft's own endpoint, and what a person types into it:
    `mode guided`, then `guided LAT LON ALT` to a point 2 nm south of the
    field. The aircraft leaves its hold, flies there and circles it; the
    companion flying the ownship knows it only as ADS-B and plans with it."""
    from companion.airspace.airport import load_airport
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("MPLCONFIGDIR", str(home / ".mpl"))
    port = free_udp_port()
    f = Flight(tmp_path, Scenario(traffic=[Aircraft("N738PL", "mavlink", 220, 4, 3000, 90,
                                                    person_url=f"udpout:127.0.0.1:{port}")]), costmap_file)
    out = tmp_path / "mavproxy.out"
    mp = start_mavproxy([f"--master=udpin:127.0.0.1:{port}", "--no-state"], tmp_path,
                        stdin=subprocess.PIPE, stdout=out.open("w"), stderr=subprocess.STDOUT, text=True)
    frame = load_airport().frame
    lat, lon, _ = frame.to_geodetic(0.0, -3704.0, 0.0)            # 2 nm south of the field

    def typed(line: str, then: str, timeout: float = 60.0) -> None:
        mp.stdin.write(line + "\n")
        mp.stdin.flush()
        end = time.monotonic() + timeout
        while then not in out.read_text():
            if time.monotonic() > end or mp.poll() is not None:
                raise AssertionError(f"MAVProxy: {line!r} got no {then!r}:\n{out.read_text()[-2000:]}")
            time.sleep(0.1)
    try:
        f.start()
        f.wait_vehicle_time(5)
        typed("mode guided", "GUIDED")
        typed(f"guided {lat:.6f} {lon:.6f} 450", "DO_REPOSITION")    # 450 m above home
        f.wait_vehicle_time(260)
        typed("long GUIDED_CHANGE_HEADING 1 180 3", "GUIDED_CHANGE_HEADING: ACCEPTED")   # south, 3 m/s² turns
        typed("long GUIDED_CHANGE_SPEED 0 45 0", "GUIDED_CHANGE_SPEED: ACCEPTED")
        typed("long GUIDED_CHANGE_ALTITUDE 0 0 0 0 0 0 900", "GUIDED_CHANGE_ALTITUDE: ACCEPTED")   # rate 0: see docs/sitl.md
        f.wait_vehicle_time(340)
        f.stop()
    finally:
        stop_mavproxy(mp)
    sitl = json.loads((tmp_path / "sitl" / "summary.json").read_text())
    person = next(a for a in sitl["aircraft"] if a["id"] == "N738PL")
    events = [e for _, e in person["events"]]
    assert "mode GUIDED" in events and any(e.startswith("guided to (0, -3704)") for e in events), events
    rows = {int(r.split(",")[0]): r.split(",") for r in
            (tmp_path / "sitl" / "trajectory.csv").read_text().splitlines()[1:] if r.split(",")[1] == "N738PL"}
    at = rows[255]
    assert math.hypot(float(at[5]), float(at[6]) + 3704.0) < 1000.0, "circling the point the person chose"
    assert float(at[4]) == pytest.approx(load_airport().field_elevation + 450.0, abs=40.0)
    assert abs(float(rows[335][7]) - 180.0) < 10.0, "then the heading the person typed"
    assert float(rows[335][4]) > float(at[4]) + 20.0, "climbing to the 900 m asked for"
    scenes = [d["scene"]["agents"] for d in f.records() if d["type"] == "decision"]
    assert any(a["id"] == "A2C4E6" for s in scenes for a in s), "the companion planned with the person's aircraft"
