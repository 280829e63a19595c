"""A flight's log folder read back (companion.app.flightlog): what `companion
plot` and `companion replay` see of the tlog."""
from __future__ import annotations

import json
import struct

from companion.airspace.airport import load_airport
from companion.app.flightlog import FlightLog
from companion.config import params_path
from companion.link.mavlink import ML

def _folder(tmp_path, name):
    folder = tmp_path / name
    folder.mkdir()
    header = {"type": "header", "airport": str(params_path("airports", "kbtp.toml")), "pattern_rules": "pattern.toml",
              "planner_params": "sorts.toml", "aircraft": "c172p.toml", "costmap": None, "planner": "sorts",
              "own_id": "OWN", "config": "companion.toml", "connect": "udpin:0.0.0.0:14550"}
    (folder / "decisions.jsonl").write_text(json.dumps(header) + "\n")
    return folder


class _Wire:
    def __init__(self):
        self.data = b""

    def write(self, b):
        self.data += struct.pack(">Q", 0) + bytes(b)


def test_a_flights_picture_leaves_out_the_positions_before_a_3d_fix(tmp_path):
    """ArduPlane sends GLOBAL_POSITION_INT before its GPS has a fix (its EKF's
    origin, near 0, 0), the first of them before any GPS_RAW_INT: the track
    read back for `companion plot` starts at the fix, so the picture is of
    the airport, not 6,000 km wide."""
    airport = load_airport()
    folder = _folder(tmp_path, "flight")
    wire = _Wire()
    mav = ML.MAVLink(wire, srcSystem=1, srcComponent=1)
    lat, lon, _ = airport.frame.to_geodetic(3000.0, 1000.0, 700.0)
    mav.global_position_int_send(0, -1120, -4461, 0, 0, 0, 0, 0, 0)      # the firmware's first: no GPS word yet
    for k in range(1, 5):                                                # no fix yet: the EKF's guess
        mav.gps_raw_int_send(0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
        mav.global_position_int_send(1000 * k, 1, 2, 0, 0, 0, 0, 0, 0)
    for k in range(5, 10):                                               # a 3-D fix: the real track
        mav.gps_raw_int_send(0, 3, int(lat * 1e7), int(lon * 1e7), 700000, 0, 0, 0, 0, 10)
        mav.global_position_int_send(1000 * k, int(lat * 1e7), int(lon * 1e7), 700000, 320000, 0, 0, 0, 0)
    (folder / "flight.tlog").write_bytes(wire.data)
    log = FlightLog.read(folder, airport)
    assert len(log.own) == 5 and log.own[0, 0] == 5.0
    assert abs(log.own[:, 1] - 3000.0).max() < 1.0 and abs(log.own[:, 2] - 1000.0).max() < 1.0


def test_a_log_without_gps_words_keeps_every_position_and_one_fixed_from_the_start_too(tmp_path):
    airport = load_airport()
    lat, lon, _ = airport.frame.to_geodetic(3000.0, 1000.0, 700.0)
    for name, gps in (("no-gps", False), ("fixed", True)):
        folder = _folder(tmp_path, name)
        wire = _Wire()
        mav = ML.MAVLink(wire, srcSystem=1, srcComponent=1)
        for k in range(4):
            mav.global_position_int_send(1000 * k, int(lat * 1e7), int(lon * 1e7), 700000, 320000, 0, 0, 0, 0)
            if gps:
                mav.gps_raw_int_send(0, 3, int(lat * 1e7), int(lon * 1e7), 700000, 0, 0, 0, 0, 10)
        (folder / "flight.tlog").write_bytes(wire.data)
        log = FlightLog.read(folder, airport)
        assert log.own[:, 0].tolist() == [0.0, 1.0, 2.0, 3.0], name
