"""What the link makes of what the autopilot sends (companion.link): traffic
altitudes on the ownship's datum (a transponder's pressure altitude and a GNSS
ellipsoid height moved by what the ownship's own instruments show between the
same datums), streams that slowed down, and a position that froze."""
from __future__ import annotations

import pytest

from companion import units
from companion.airspace.airport import load_airport
from companion.link.datum import AltitudeDatum
from companion.link.mavlink import ML
from companion.link.vehicle import LinkConfig, MavlinkVehicle
from sitl_harness import free_udp_port

AP = load_airport()


def test_pressure_altitude_is_the_isa_height_of_the_pressure():
    assert units.pressure_altitude(1013.25) == pytest.approx(0.0, abs=1e-6)
    assert units.pressure_altitude(units.pressure_hpa(1500.0)) == pytest.approx(1500.0, abs=0.01)
    # on a high-pressure day an aircraft at 1000 m MSL reads ~140 m lower on a transponder
    high = units.pressure_altitude(units.pressure_hpa(1000.0, 1030.0))
    assert 125.0 < 1000.0 - high < 155.0


def test_reports_come_onto_the_ownships_datum():
    d = AltitudeDatum()
    assert d.to_msl(800.0, geometric=False) == 800.0 and d.to_msl(800.0, geometric=True) == 800.0
    own_msl = 700.0
    d.on_pressure(units.pressure_hpa(own_msl, 1030.0), own_msl)
    d.on_gps(own_msl, own_msl - 34.0)                  # KBTP: the ellipsoid 34 m above the geoid (N = -34 m)
    traffic = 700.0
    assert d.to_msl(units.pressure_altitude(units.pressure_hpa(traffic, 1030.0)), False) == pytest.approx(traffic,
                                                                                                          abs=0.5)
    assert d.to_msl(traffic - 34.0, True) == pytest.approx(traffic, abs=1e-6)


def _message(mav, kind: str, *fields):
    return getattr(mav, f"{kind}_encode")(*fields)


def test_the_link_puts_a_pressure_report_at_the_ownships_altitude():
    """The ownship at 700 m MSL on a 1030-hPa day; traffic at the same 700 m
    reports its transponder's pressure altitude, ~560 m: the table has it at
    700 m, not 140 m below (the vertical separation that matters)."""
    link = MavlinkVehicle(LinkConfig(f"udpout:127.0.0.1:{free_udp_port()}"), AP.frame, AP.field_elevation)
    try:
        mav = ML.MAVLink(None, srcSystem=1, srcComponent=1)
        lat, lon, _ = AP.frame.to_geodetic(0.0, 0.0, 700.0)
        feed = [_message(mav, "heartbeat", ML.MAV_TYPE_FIXED_WING, ML.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0),
                _message(mav, "global_position_int", 1000, int(lat * 1e7), int(lon * 1e7), 700000,
                         int((700.0 - AP.field_elevation) * 1000), 4500, 0, 0, 0)]
        for k in range(30):
            feed.append(_message(mav, "scaled_pressure", 1000 + k, units.pressure_hpa(700.0, 1030.0), 0.0, 2000))
        tlat, tlon, _ = AP.frame.to_geodetic(2000.0, 2000.0, 700.0)
        p_alt = units.pressure_altitude(units.pressure_hpa(700.0, 1030.0))
        flags = ML.ADSB_FLAGS_VALID_COORDS | ML.ADSB_FLAGS_VALID_ALTITUDE
        feed.append(_message(mav, "adsb_vehicle", 0xABCDEF, int(tlat * 1e7), int(tlon * 1e7),
                             ML.ADSB_ALTITUDE_TYPE_PRESSURE_QNH, int(p_alt * 1000), 0, 0, 0, b"N1", 1, 0, flags, 1200))
        for m in feed:
            m.pack(mav)
            link._receive(m)
        track = link.traffic.tracks[0xABCDEF]
        assert p_alt < 570.0
        assert track.position[2] == pytest.approx(700.0, abs=3.0)
    finally:
        link.close()


def test_streams_slowed_by_someone_elses_request_are_noticed():
    """A ground station on the companion's port sends REQUEST_DATA_STREAM:
    ArduPilot resets the rates the companion asked for (GLOBAL_POSITION_INT
    from 10 Hz to the GCS's 2); the link notices within the rate window."""
    link = MavlinkVehicle(LinkConfig(f"udpout:127.0.0.1:{free_udp_port()}"), AP.frame, AP.field_elevation)
    try:
        mav = ML.MAVLink(None, srcSystem=1, srcComponent=1)
        lat, lon, _ = AP.frame.to_geodetic(0.0, 0.0, 700.0)

        def feed(t0, t1, hz):
            for k in range(int((t1 - t0) * hz)):
                ms = int((t0 + k / hz) * 1000)
                for m in (mav.global_position_int_encode(ms, int(lat * 1e7), int(lon * 1e7), 700000, 320000,
                                                         4500, 0, 0, 0),
                          mav.attitude_encode(ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)):
                    m.pack(mav)
                    link._receive(m)
        hb = mav.heartbeat_encode(ML.MAV_TYPE_FIXED_WING, ML.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)
        hb.pack(mav)
        link._receive(hb)
        feed(0.0, 1.0, 10.0)
        link.request_streams()
        feed(1.0, 20.0, 10.0)
        assert link.slow_streams(20.0) == {}, "at the asked 10 Hz"
        feed(20.0, 30.0, 2.0)                                      # a GCS's REQUEST_DATA_STREAM, 2 Hz
        slow = link.slow_streams(30.0)
        assert set(slow) == {"GLOBAL_POSITION_INT", "ATTITUDE"} and slow["GLOBAL_POSITION_INT"] == pytest.approx(2.0, abs=0.25)
    finally:
        link.close()


def test_a_position_frozen_with_fresh_times_or_one_the_ekf_disowns_makes_the_ownship_stale():
    """GPS lost: ArduPilot keeps sending GLOBAL_POSITION_INT with fresh times
    and the last position ('we send stale data'), and its EKF_STATUS_REPORT
    loses POS_HORIZ_ABS. Either way the ownship goes stale (the loop's
    failsafe), and comes back with the GPS."""
    link = MavlinkVehicle(LinkConfig(f"udpout:127.0.0.1:{free_udp_port()}"), AP.frame, AP.field_elevation)
    try:
        mav = ML.MAVLink(None, srcSystem=1, srcComponent=1)
        lat, lon, _ = AP.frame.to_geodetic(0.0, 0.0, 700.0)

        def send(*msgs):
            for m in msgs:
                m.pack(mav)
                link._receive(m)

        def position(ms, north_m):
            la, lo, _ = AP.frame.to_geodetic(0.0, north_m, 700.0)
            return mav.global_position_int_encode(ms, int(la * 1e7), int(lo * 1e7), 700000, 320000, 4500, 0, 0, 0)
        send(mav.heartbeat_encode(ML.MAV_TYPE_FIXED_WING, ML.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0))
        for k in range(10):
            send(position(100 * k, 4.5 * k))
        assert link.ownship.state(0.9) is not None
        for k in range(10, 40):                       # three seconds of the same place, "at 45 m/s"
            send(position(100 * k, 4.5 * 9))
        assert link.ownship.age(3.9) == pytest.approx(3.0), "aged from its first time"
        assert link.ownship.state(3.9, max_age_s=2.0) is None and link.ownship.frozen == 30
        send(position(4000, 4.5 * 40))                # the GPS back
        assert link.ownship.state(4.0) is not None
        lost = ML.EKF_ATTITUDE | ML.EKF_VELOCITY_VERT | ML.EKF_POS_VERT_ABS
        send(mav.ekf_status_report_encode(lost, 0.1, 0.1, 0.1, 0.1, 0.0), position(4100, 4.5 * 41))
        assert link.ownship.state(4.1) is None and link.ownship.age(4.1) is None
        healthy = lost | ML.EKF_VELOCITY_HORIZ | ML.EKF_POS_HORIZ_ABS | ML.EKF_POS_HORIZ_REL
        send(mav.ekf_status_report_encode(healthy, 0.1, 0.1, 0.1, 0.1, 0.0), position(4200, 4.5 * 42))
        assert link.ownship.state(4.2) is not None
    finally:
        link.close()
