"""The SITL's MAVLink endpoint as clients see it: streams, ADS-B, missions and
an AUTO landing, parameters, FTP refusal, the watchdog, fuzzed input, the tlog."""
import json
import math
import os
import random
import shutil
import subprocess
import sys
import time

import pytest

from companion import units
from companion.airspace.airport import load_airport
from companion.link.mavlink import PLANE_MODES
from companion.link.mavlink import ML
from sitl_harness import Client, free_udp_port, fuzz_frames, scenario_file, start_sitl, stop_sitl

AIRPORT = load_airport()


def final_spawn(runway="26", nm=3.0) -> str:
    rw = AIRPORT.runway(runway)
    e, n = rw.from_runway(-units.nm_to_m(nm), 0.0)
    bearing = math.degrees(math.atan2(e, n)) % 360
    dist_nm = units.m_to_nm(math.hypot(e, n))
    alt_ft = units.m_to_ft(AIRPORT.field_elevation + units.nm_to_m(nm) * math.tan(math.radians(3)))
    return (f"bearing_deg = {bearing:.3f}\ndistance_nm = {dist_nm:.4f}\naltitude_ft = {alt_ft:.0f}\n"
            f"heading_deg = {math.degrees(rw.heading):.2f}\nairspeed_kt = 75")


def run(tmp_path, mode="GUIDED", traffic=0, speed="20", extra="", spawn=None, flags=(), compid=191):
    port = free_udp_port()
    scen = scenario_file(tmp_path / "s.toml", f"udpout:127.0.0.1:{port}", mode=mode,
                         traffic=traffic, extra=extra, spawn=spawn)
    proc = start_sitl(scen, tmp_path / "out", "--speedup", speed, *flags)
    client = Client(f"udpin:127.0.0.1:{port}", compid=compid)
    client.wait("HEARTBEAT", timeout=60)
    return client, proc


def upload(c: Client, items) -> int:
    """MISSION_COUNT, answer each MISSION_REQUEST_INT, return the MISSION_ACK type."""
    c.conn.mav.mission_count_send(1, 1, len(items), 0)
    sent = set()
    for _ in range(2000):
        c.pump(0.01)
        req = c.latest.pop("MISSION_REQUEST_INT", None)
        if req is not None and req.seq < len(items):
            seq, frame, cmd, lat, lon, alt = items[req.seq]
            c.conn.mav.mission_item_int_send(1, 1, seq, frame, cmd, 0, 1, 0, 0, 0, 0,
                                             int(round(lat * 1e7)), int(round(lon * 1e7)), alt, 0)
            sent.add(req.seq)
        ack = c.latest.pop("MISSION_ACK", None)
        if ack is not None:
            return ack.type
    raise AssertionError("no MISSION_ACK")


@pytest.mark.slow
def test_auto_landing_over_mavlink_from_a_3nm_final(tmp_path):
    c, proc = run(tmp_path, mode="GUIDED", spawn=final_spawn(), speed="30")
    try:
        rw = AIRPORT.runway("26")
        e, n = rw.from_runway(150.0, 0.0)
        lat, lon, _ = AIRPORT.frame.to_geodetic(float(e), float(n), AIRPORT.field_elevation)
        fr = AIRPORT.frame
        items = [(0, ML.MAV_FRAME_GLOBAL, 16, fr.lat0_deg, fr.lon0_deg, AIRPORT.field_elevation),
                 (1, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT, 21, lat, lon, 0.0)]
        assert upload(c, items) == ML.MAV_MISSION_ACCEPTED
        assert c.set_mode("AUTO") == ML.MAV_RESULT_ACCEPTED
        c.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == ML.MAV_LANDED_STATE_LANDING)
        c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1
               and not m.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED, timeout=120)   # stopped, disarmed
        assert c.latest["EXTENDED_SYS_STATE"].landed_state == ML.MAV_LANDED_STATE_ON_GROUND
    finally:
        c.close()
        stop_sitl(proc)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    own = summary["aircraft"][0]
    assert own["outcome"] == "landed", own
    assert own["touchdown"]["runway"] == "26" and own["touchdown"]["sink_fpm"] < 500


@pytest.mark.slow
def test_streams_adsb_params_ftp_and_requests(tmp_path):
    c, proc = run(tmp_path, traffic=2, speed="10")
    try:
        c.keep = True
        c.wait_sim(8)
        for kind in ("GLOBAL_POSITION_INT", "ATTITUDE", "VFR_HUD", "SYS_STATUS", "SYSTEM_TIME",
                     "HEARTBEAT", "ADSB_VEHICLE", "EXTENDED_SYS_STATE"):
            assert c.counts.get(kind, 0) > 0, kind
        hb = c.latest["HEARTBEAT"]
        assert hb.type == ML.MAV_TYPE_FIXED_WING and hb.autopilot == ML.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert hb.custom_mode == PLANE_MODES["GUIDED"]
        # ADS-B of both traffic aircraft, with realistic fields
        adsb = [m for m in c.all if m.get_type() == "ADSB_VEHICLE"]
        callsigns = {m.callsign for m in adsb}
        assert callsigns == {"TFC1", "TFC2"}
        a = adsb[-1]
        assert 0 < a.ICAO_address <= 0xFFFFFF and a.emitter_type == ML.ADSB_EMITTER_TYPE_LIGHT
        assert a.flags & ML.ADSB_FLAGS_VALID_COORDS and a.tslc <= 5 and a.squawk == 1200
        assert abs(a.altitude / 1000 - units.ft_to_m(2900)) < 200
        # GLOBAL_POSITION_INT at ~10 Hz of sim time
        gpi = [m.time_boot_ms for m in c.all if m.get_type() == "GLOBAL_POSITION_INT"]
        span = (gpi[-1] - gpi[0]) / 1000.0
        assert 8.0 < (len(gpi) - 1) / span < 12.0
        # SYSTEM_TIME is sim time
        st = c.latest["SYSTEM_TIME"]
        assert abs(st.time_boot_ms / 1000.0 - c.sim_s) < 2.0
        # SET_MESSAGE_INTERVAL: ATTITUDE off
        assert c.command_long(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_ATTITUDE, -1) == ML.MAV_RESULT_ACCEPTED
        c.pump(0.3)
        n = c.counts["ATTITUDE"]
        c.wait_sim(3)
        assert c.counts["ATTITUDE"] == n
        # REQUEST_MESSAGE: AUTOPILOT_VERSION and HOME_POSITION
        assert c.command_long(ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ML.MAV_RESULT_ACCEPTED
        v = c.wait("AUTOPILOT_VERSION")
        assert v.capabilities & ML.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        assert c.command_long(ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_HOME_POSITION) == ML.MAV_RESULT_ACCEPTED
        home = c.wait("HOME_POSITION")
        assert abs(home.altitude / 1000 - AIRPORT.field_elevation) < 0.01
        # parameters
        c.conn.mav.param_request_list_send(1, 1)
        c.pump(1.0)
        names = {m.param_id for m in c.all if m.get_type() == "PARAM_VALUE"}
        assert {"AIRSPEED_MIN", "AIRSPEED_MAX", "ARMING_CHECK", "CWD_ENABLE", "CWD_TIMEOUT", "CWD_ACTION"} <= names
        c.conn.mav.param_set_send(1, 1, b"AIRSPEED_MAX", 35.0, ML.MAV_PARAM_TYPE_REAL32)
        c.wait("PARAM_VALUE", lambda m: m.param_id == "AIRSPEED_MAX" and m.param_value == 35.0)
        assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 40.0, 0) == ML.MAV_RESULT_DENIED     # now above max
        c.conn.mav.param_set_send(1, 1, b"AIRSPEED_MAX", math.nan, ML.MAV_PARAM_TYPE_REAL32)
        c.wait("PARAM_VALUE", lambda m: m.param_id == "AIRSPEED_MAX")
        c.pump(0.3)
        assert c.latest["PARAM_VALUE"].param_value == 35.0                       # NaN ignored
        # MAVLink FTP is refused with a NAK
        c.conn.mav.file_transfer_protocol_send(0, 1, 1, [1, 0, 0, 4] + [0] * 247)
        ftp = c.wait("FILE_TRANSFER_PROTOCOL")
        assert ftp.payload[3] == 129 and ftp.payload[12] == 10
    finally:
        c.close()
        stop_sitl(proc)


@pytest.mark.slow
def test_watchdog_takes_a_silent_companion_to_loiter(tmp_path):
    """The same rule and parameters as params/ardupilot/companion_watchdog.lua
    on ArduPlane: CWD_TIMEOUT s in GUIDED without the companion's heartbeat."""
    c, proc = run(tmp_path, speed="4", extra="[mavlink]\nwatchdog_s = 2")
    try:
        assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 1, 90.0, 3.0) == ML.MAV_RESULT_ACCEPTED   # we command it
        c.pump(3.0)                                                             # heartbeats: fine
        assert c.latest["HEARTBEAT"].custom_mode == PLANE_MODES["GUIDED"]
        c.pump(6.0, heartbeat=False)                                            # silence
        c.wait("HEARTBEAT", lambda m: m.custom_mode == PLANE_MODES["LOITER"], timeout=10)
        st = c.wait("STATUSTEXT", lambda m: "CWD" in m.text)
        assert "companion lost" in st.text and "mode 12" in st.text
        # with the action set to RTL, GUIDED entered again and no companion heard from then on: RTL
        assert c.set_param("CWD_ACTION", PLANE_MODES["RTL"]) == PLANE_MODES["RTL"]
        assert c.set_mode("GUIDED") == ML.MAV_RESULT_ACCEPTED
        c.pump(6.0, heartbeat=False)
        assert c.latest["HEARTBEAT"].custom_mode == PLANE_MODES["RTL"]
    finally:
        c.close()
        stop_sitl(proc)


@pytest.mark.slow
def test_heartbeats_of_another_component_do_not_keep_the_watchdog_quiet(tmp_path):
    c, proc = run(tmp_path, speed="4", extra="[mavlink]\nwatchdog_s = 2")
    try:
        assert c.set_param("CWD_COMPID", 150) == 150    # it watches for component 150: ours (191) do not count
        mav = c.conn.mav
        mav.srcComponent = 150
        c.heartbeat()                                   # the watched companion, heard once
        mav.srcComponent = 191
        c.pump(5.0)
        c.wait("HEARTBEAT", lambda m: m.custom_mode == PLANE_MODES["LOITER"], timeout=10)
    finally:
        c.close()
        stop_sitl(proc)


@pytest.mark.slow
def test_guided_of_a_ground_station_before_any_companion_is_left_alone(tmp_path):
    """No companion heard since boot: GUIDED is a ground station's (a person
    flying it from MAVProxy), and the watchdog stays out of the way. The
    client is a ground station's component: with the companion's (191), a
    heartbeat it sent before CWD_COMPID changed was a companion heard, and
    under load the watchdog then took the aircraft to LOITER."""
    c, proc = run(tmp_path, speed="4", extra="[mavlink]\nwatchdog_s = 2", compid=ML.MAV_COMP_ID_MISSIONPLANNER)
    try:
        c.keep = True
        assert c.set_param("CWD_COMPID", 150) == 150    # nobody of that component on the link
        assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 1, 90.0, 3.0) == ML.MAV_RESULT_ACCEPTED
        c.pump(8.0)
        assert c.latest["HEARTBEAT"].custom_mode == PLANE_MODES["GUIDED"]
        assert not any(m.get_type() == "STATUSTEXT" and "CWD" in m.text for m in c.all)
    finally:
        c.close()
        stop_sitl(proc)


@pytest.mark.slow
def test_ten_thousand_random_and_mutated_frames_do_not_break_it(tmp_path):
    c, proc = run(tmp_path, speed="5")
    try:
        rng = random.Random(7)
        mav = c.conn.mav
        good = []
        mav.send_callback = lambda m: good.append(bytes(m.get_msgbuf()))
        mav.send_callback_args, mav.send_callback_kwargs = (), {}
        c.heartbeat()
        mav.command_int_send(1, 1, 0, ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 0, 40.0, 0, 0, 0, 0, 0)
        mav.param_request_read_send(1, 1, b"AIRSPEED_MIN", -1)
        frames = fuzz_frames(rng, good, 10000)
        sock, vehicle = c.conn.port, next(iter(c.conn.clients))
        for k, f in enumerate(frames):
            sock.sendto(f, vehicle)
            if k % 200 == 199:
                time.sleep(0.02)            # bursts the sim's socket buffer can hold
        c.pump(2.0)
        assert proc.poll() is None, stop_sitl(proc)[-3000:]
        # still alive and answering
        assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 41.0, 0) == ML.MAV_RESULT_ACCEPTED
        c.wait_sim(2)
    finally:
        c.close()
        out = stop_sitl(proc)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    stats = summary["aircraft"][0]["mavlink"]
    assert stats["bad_frames"] + stats["unknown_messages"] >= 9000, stats
    assert "malformed MAVLink" in out
    assert proc.returncode == 0, out[-2000:]


@pytest.mark.slow
def test_mavlogdump_reads_the_tlog(tmp_path):
    c, proc = run(tmp_path, speed="10")
    try:
        c.wait_sim(5)
        assert c.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 40.0, 0) == ML.MAV_RESULT_ACCEPTED
    finally:
        c.close()
        stop_sitl(proc)
    tlog = tmp_path / "out" / "OWN.tlog"
    tool = shutil.which("mavlogdump.py", path=os.path.dirname(sys.executable))
    assert tool, "pymavlink's mavlogdump.py is not installed next to this Python"
    res = subprocess.run([sys.executable, tool, "--types", "GLOBAL_POSITION_INT,COMMAND_INT,COMMAND_ACK",
                          str(tlog)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("GLOBAL_POSITION_INT") > 20
    assert "COMMAND_INT" in res.stdout and "COMMAND_ACK" in res.stdout


@pytest.mark.slow
def test_two_companions_each_get_their_own_endpoint_and_see_each_other(tmp_path):
    p1, p2 = free_udp_port(), free_udp_port()
    text = f'''name = "two"
duration_s = 600
[[aircraft]]
id = "AAA"
controller = "mavlink"
url = "udpout:127.0.0.1:{p1}"
sysid = 1
[aircraft.spawn]
bearing_deg = 90
distance_nm = 4
altitude_ft = 3000
[[aircraft]]
id = "BBB"
controller = "mavlink"
port = {p2}
sysid = 2
[aircraft.spawn]
bearing_deg = 270
distance_nm = 4
altitude_ft = 3500
'''
    (tmp_path / "two.toml").write_text(text)
    proc = start_sitl(tmp_path / "two.toml", tmp_path / "out", "--speedup", "5")
    a, b = Client(f"udpin:127.0.0.1:{p1}"), Client(f"udpin:127.0.0.1:{p2}", sysid=2)
    try:
        a.wait("HEARTBEAT", timeout=60)
        b.wait("HEARTBEAT", timeout=60)
        a.wait("ADSB_VEHICLE", timeout=30)
        b.wait("ADSB_VEHICLE", timeout=30)
        assert a.latest["HEARTBEAT"].get_srcSystem() == 1 and b.latest["HEARTBEAT"].get_srcSystem() == 2
        assert a.latest["ADSB_VEHICLE"].callsign == "BBB" and b.latest["ADSB_VEHICLE"].callsign == "AAA"
        alt_b = a.latest["ADSB_VEHICLE"].altitude / 1000
        assert abs(alt_b - units.ft_to_m(3500)) < 60
    finally:
        a.close()
        b.close()
        stop_sitl(proc)


def test_a_ground_stations_fly_to_is_flown_and_bad_ones_refused(tmp_path):
    """DO_REPOSITION (as MAVProxy's `guided LAT LON ALT` sends it) from
    LOITER with the change-mode flag: GUIDED, then to the point; the older
    MISSION_ITEM with current = 2 only in GUIDED; a terrain frame, NaN or
    a point below the field refused."""
    ap = AIRPORT
    c, proc = run(tmp_path, mode="LOITER")
    try:
        lat, lon, _ = ap.frame.to_geodetic(0.0, -3000.0, 0.0)
        x, y = int(round(lat * 1e7)), int(round(lon * 1e7))
        rel = ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        assert c.command_int(ML.MAV_CMD_DO_REPOSITION, rel, -1, 0, 0, 0, x, y, 400.0) == ML.MAV_RESULT_FAILED, \
            "not in GUIDED and not asked to change mode"
        assert c.command_int(ML.MAV_CMD_DO_REPOSITION, ML.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, -1, 1, 0, 0, x, y,
                             400.0) == ML.MAV_RESULT_DENIED
        assert c.command_int(ML.MAV_CMD_DO_REPOSITION, rel, -1, 1, 0, 0, x, y, 5.0) == ML.MAV_RESULT_DENIED
        assert c.command_int(ML.MAV_CMD_DO_REPOSITION, rel, -1, 1, 0, 0, x, y, float("nan")) == ML.MAV_RESULT_DENIED
        assert c.command_int(ML.MAV_CMD_DO_REPOSITION, rel, -1, 1, 0, 0, x, y, 400.0) == ML.MAV_RESULT_ACCEPTED
        c.pump(0.5)
        assert c.wait("HEARTBEAT").custom_mode == PLANE_MODES["GUIDED"]
        # the older way, in GUIDED now: a point 1 km further south
        lat2, lon2, _ = ap.frame.to_geodetic(0.0, -4000.0, 0.0)
        c.latest.pop("MISSION_ACK", None)
        c.conn.mav.mission_item_int_send(1, 1, 0, rel, ML.MAV_CMD_NAV_WAYPOINT, 2, 0, 0, 0, 0, 0,
                                         int(round(lat2 * 1e7)), int(round(lon2 * 1e7)), 350.0, 0)
        assert c.wait("MISSION_ACK").type == ML.MAV_MISSION_ACCEPTED
        c.wait_sim(400)
        p = c.position()
        e, n, _ = ap.frame.to_local(p.lat / 1e7, p.lon / 1e7, p.alt / 1000.0)
        assert math.hypot(e, n + 4000.0) < 900.0, (e, n)
        assert p.relative_alt / 1000.0 == pytest.approx(350.0, abs=40.0)
    finally:
        c.close()
        stop_sitl(proc)


def test_the_parameter_table_takes_only_finite_values_within_bounds_and_keeps_their_type():
    """PARAM_SET's rules, as ArduPilot's: a value outside its range, NaN or for
    a read-only parameter is refused (the old value stays); an integer one is
    stored as an int and sent as INT32."""
    from companion.link.mavlink import ML as M
    from sitl.mavlink.endpoint.parameters import Parameter, ParameterTable
    t = ParameterTable({"AIRSPEED_MIN": Parameter(20.0, 5.0, 100.0), "ADSB_TYPE": Parameter(1, 0, 10, integer=True),
                        "SYSID_THISMAV": Parameter(1, 1, 255, integer=True, read_only=True)})
    assert t.names == ["AIRSPEED_MIN", "ADSB_TYPE", "SYSID_THISMAV"] and len(t) == 3 and "ADSB_TYPE" in t
    assert not t.set("AIRSPEED_MIN", 150.0) and not t.set("AIRSPEED_MIN", float("nan"))
    assert t["AIRSPEED_MIN"].value == 20.0
    assert t.set("AIRSPEED_MIN", 25.5) and t["AIRSPEED_MIN"].value == 25.5
    assert t.set("ADSB_TYPE", 3.0) and t["ADSB_TYPE"].value == 3 and isinstance(t["ADSB_TYPE"].value, int)
    assert t["ADSB_TYPE"].mav_type == M.MAV_PARAM_TYPE_INT32 and t["AIRSPEED_MIN"].mav_type == M.MAV_PARAM_TYPE_REAL32
    assert not t.set("SYSID_THISMAV", 7) and t["SYSID_THISMAV"].value == 1
