"""Messages in: the companion's heartbeat, commands (COMMAND_LONG and
COMMAND_INT, each MAV_CMD its own method), modes, the GUIDED targets,
arming, message intervals and data streams, TIMESYNC, FTP refused."""
from __future__ import annotations

import math
import struct
import time

from companion.link.mavlink import ML, PLANE_MODE_NAMES
from sitl.mavlink.endpoint.config import (
    ACCEPTED,
    DEFAULT_INTERVALS,
    DENIED,
    FAILED,
    FORCE_DISARM,
    LOCATION_COMMANDS,
    MODES_FLOWN,
    STREAM_GROUPS,
    UNSUPPORTED,
    finite,
)
from sitl.vehicle.autopilot import NAV_WAYPOINT


class Commands:
    """The endpoint's messages in (a part of VehicleEndpoint, over its state)."""

    def _on_HEARTBEAT(self, msg, peer) -> None:
        if msg.type == ML.MAV_TYPE_ONBOARD_CONTROLLER and self._companion in (None, peer):
            self._companion = peer
        if peer == self._companion:
            self.companion_heartbeats += 1
        want_sys = int(self.params["CWD_SYSID"].value) or self.sysid
        if msg.get_srcSystem() == want_sys and msg.get_srcComponent() == int(self.params["CWD_COMPID"].value):
            self._companion_heard = (self.now, time.monotonic())
            self._watchdog_tripped_in_guided = False

    def _on_COMMAND_LONG(self, msg, peer) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        if msg.command in LOCATION_COMMANDS and finite(p[4], p[5]):
            p[4], p[5] = p[4] * 1e7, p[5] * 1e7
        frame = ML.MAV_FRAME_GLOBAL                 # ArduPilot >= 4.5 reads a long as an int
        self._command(msg.command, frame, p, peer, long_form=True)

    def _on_COMMAND_INT(self, msg, peer) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        self._command(msg.command, msg.frame, p, peer, long_form=False)

    def _command(self, command: int, frame: int, p: list, peer, long_form: bool) -> None:
        self.stats.commands += 1
        entry = ML.enums["MAV_CMD"].get(command)
        handler = getattr(self, "_cmd_" + entry.name.removeprefix("MAV_CMD_"), None) if entry else None
        result = UNSUPPORTED if handler is None else handler(frame, p, peer)
        self.mav.command_ack_send(command, self._result(result), 0, 0, peer[0], peer[1])

    def _autopilot_mode(self) -> str:
        return self.vehicle.autopilot.mode

    def _set_mode(self, custom_mode: int) -> int:
        name = PLANE_MODE_NAMES.get(int(custom_mode))
        if name not in MODES_FLOWN:
            return FAILED
        if self.vehicle.crash is not None:
            return FAILED
        ok = self.vehicle.autopilot.set_mode(name, self.vehicle.sample)
        return ACCEPTED if ok else FAILED

    def _cmd_DO_SET_MODE(self, frame, p, peer) -> int:
        if not finite(p[0], p[1]):
            return DENIED
        if not int(p[0]) & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DENIED
        return self._set_mode(int(p[1]))

    def _on_SET_MODE(self, msg, peer) -> None:
        if not msg.base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = DENIED
        else:
            result = self._set_mode(msg.custom_mode)
        self.mav.command_ack_send(ML.MAVLINK_MSG_ID_SET_MODE, self._result(result), 0, 0,
                                  peer[0], peer[1])

    def _guided(self, peer):
        self._companion = peer
        return self.vehicle.autopilot.guided

    def _cmd_GUIDED_CHANGE_SPEED(self, frame, p, peer) -> int:
        if not finite(p[0], p[1], p[2]):
            return DENIED
        if self._autopilot_mode() != "GUIDED":
            return FAILED
        if int(p[0]) != ML.SPEED_TYPE_AIRSPEED or p[0] != int(p[0]) or p[2] < 0:
            return DENIED
        if not self.params["AIRSPEED_MIN"].value <= p[1] <= self.params["AIRSPEED_MAX"].value:
            return DENIED
        g = self._guided(peer)
        g.airspeed, g.airspeed_accel = float(p[1]), float(p[2])
        return ACCEPTED

    def _cmd_GUIDED_CHANGE_ALTITUDE(self, frame, p, peer) -> int:
        if not finite(p[2], p[6]):
            return DENIED
        if self._autopilot_mode() != "GUIDED":
            return FAILED
        z, rate = float(p[6]), float(p[2])
        alt = self._in_frame(frame, z)
        if alt is None:
            return DENIED
        if z in (0.0, -1.0) or rate < 0 or not -500.0 < alt - self._home[2] < 10000.0:
            return DENIED
        g = self._guided(peer)
        g.altitude, g.climb_rate = alt, rate
        g.rate_reanchored = self.config.firmware != "4.5"
        return ACCEPTED

    def _cmd_GUIDED_CHANGE_HEADING(self, frame, p, peer) -> int:
        if not finite(p[0], p[1], p[2]):
            return DENIED
        if self._autopilot_mode() != "GUIDED":
            return FAILED
        kind = int(p[0])
        if p[0] != kind or kind not in (0, 1, 2):
            return DENIED
        g = self._guided(peer)
        if kind == 2:                                            # HEADING_TYPE_DEFAULT
            g.heading = None
            return ACCEPTED
        if not 0.0 <= p[1] < 360.0 or p[2] < 0:
            return DENIED
        g.heading, g.heading_type = math.radians(p[1]), kind
        g.lateral_accel = max(float(p[2]), 0.05)
        return ACCEPTED

    def _cmd_DO_CHANGE_SPEED(self, frame, p, peer) -> int:
        if not finite(p[0], p[1]):
            return DENIED
        if self._autopilot_mode() not in ("GUIDED", "AUTO"):
            return FAILED
        kind, speed = int(p[0]), float(p[1])
        if kind == ML.SPEED_TYPE_GROUNDSPEED:
            return ACCEPTED                      # ArduPlane: sets MIN_GROUNDSPEED only
        if kind != ML.SPEED_TYPE_AIRSPEED:
            return ACCEPTED                      # climb/descent speed types are ignored
        ap = self.vehicle.autopilot
        if speed == -2:
            ap.airspeed_override = None
            return ACCEPTED
        if not self.params["AIRSPEED_MIN"].value <= speed <= self.params["AIRSPEED_MAX"].value:
            return DENIED
        ap.airspeed_override = speed
        if self._autopilot_mode() == "GUIDED":
            self._guided(peer).airspeed = speed
        return ACCEPTED

    def _cmd_DO_REPOSITION(self, frame, p, peer) -> int:
        """A ground station's fly-to (MAVProxy's `guided LAT LON ALT`): to the
        point, then loiter there; GUIDED entered first if the flags ask."""
        ap = self.vehicle.autopilot
        point = self._fly_to_point(p[4] / 1e7, p[5] / 1e7, frame, p[6])
        if not finite(p[1]) or point is None:
            return DENIED
        if ap.mode != "GUIDED":
            if not int(p[1]) & ML.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE or not ap.set_mode("GUIDED", self.vehicle.sample):
                return FAILED
        ap.guide_to(*point, self.now)
        return ACCEPTED

    def _guided_waypoint(self, msg, peer, scale: float) -> None:
        """A MISSION_ITEM with current = 2 (a fly-to the older way): in GUIDED only, as ArduPlane."""
        ap = self.vehicle.autopilot
        point = self._fly_to_point(msg.x / scale, msg.y / scale, msg.frame, msg.z)
        ok = ap.mode == "GUIDED" and msg.command == NAV_WAYPOINT and point is not None
        if ok:
            ap.guide_to(*point, self.now)
        self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_ACCEPTED if ok else ML.MAV_MISSION_ERROR, 0)

    def _fly_to_point(self, lat: float, lon: float, frame: int, z: float):
        """A fly-to's (east, north, altitude MSL): None if not finite, off the
        globe, in a frame not flown, or not at least 30 m above the field."""
        if not finite(lat, lon, z) or not (-90 <= lat <= 90 and -180 <= lon <= 180):
            return None
        alt = self._in_frame(frame, z)
        if alt is None or not self._home[2] + 30.0 <= alt <= 15000.0:
            return None
        return (*self.vehicle.autopilot.local_of(lat, lon), alt)

    def _in_frame(self, frame: int, z: float) -> float | None:
        """An altitude given in a command's frame, as m MSL (None: a frame not flown)."""
        if frame in (ML.MAV_FRAME_GLOBAL_RELATIVE_ALT, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return self._home[2] + z
        if frame in (ML.MAV_FRAME_GLOBAL, ML.MAV_FRAME_GLOBAL_INT):
            return z
        return None

    def _cmd_COMPONENT_ARM_DISARM(self, frame, p, peer) -> int:
        if not finite(p[0], p[1]):
            return DENIED
        ap = self.vehicle.autopilot
        if p[0] == 1:
            if self.vehicle.crash is not None:
                return FAILED
            ap.armed = True
            return ACCEPTED
        if p[0] == 0:
            if not self.vehicle.on_ground and int(p[1]) != FORCE_DISARM:
                return FAILED                     # no disarming in flight unless forced
            ap.armed = False
            return ACCEPTED
        return DENIED

    def _cmd_SET_MESSAGE_INTERVAL(self, frame, p, peer) -> int:
        if not finite(p[0], p[1]):
            return DENIED
        msg_id, interval_us = int(p[0]), p[1]
        if msg_id not in DEFAULT_INTERVALS and msg_id not in (ML.MAVLINK_MSG_ID_ADSB_VEHICLE,
                                                              ML.MAVLINK_MSG_ID_HEARTBEAT):
            return DENIED
        if msg_id == ML.MAVLINK_MSG_ID_HEARTBEAT:
            return ACCEPTED if interval_us in (0, 1e6) else DENIED
        if interval_us == -1:
            self.intervals[msg_id] = None
        elif interval_us == 0:
            self.intervals[msg_id] = DEFAULT_INTERVALS.get(msg_id, 1.0)
        elif interval_us > 0:
            self.intervals[msg_id] = max(interval_us * 1e-6, 0.001)
        else:
            return DENIED
        self._next_send.pop(msg_id, None)
        return ACCEPTED

    def _cmd_REQUEST_MESSAGE(self, frame, p, peer) -> int:
        if not finite(p[0]):
            return DENIED
        return ACCEPTED if self._send_once(int(p[0])) else DENIED

    def _cmd_REQUEST_AUTOPILOT_CAPABILITIES(self, frame, p, peer) -> int:
        self._send_once(ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        return ACCEPTED

    def _cmd_GET_HOME_POSITION(self, frame, p, peer) -> int:
        self._send_once(ML.MAVLINK_MSG_ID_HOME_POSITION)
        return ACCEPTED

    def _on_REQUEST_DATA_STREAM(self, msg, peer) -> None:
        ids = (DEFAULT_INTERVALS if msg.req_stream_id == ML.MAV_DATA_STREAM_ALL
               else STREAM_GROUPS.get(msg.req_stream_id, ()))
        for mid in ids:
            if not msg.start_stop:
                self.intervals[mid] = None
            elif msg.req_message_rate > 0:
                self.intervals[mid] = 1.0 / msg.req_message_rate
            self._next_send.pop(mid, None)

    def _on_TIMESYNC(self, msg, peer) -> None:
        if msg.tc1 == 0:
            self.mav.timesync_send(int(self.now * 1e9), msg.ts1)

    def _on_FILE_TRANSFER_PROTOCOL(self, msg, peer) -> None:
        """MAVLink-FTP is refused with a NAK (FileNotFound), so a ground
        station falls back to the parameter protocol at once."""
        payload = bytes(msg.payload)
        seq = struct.unpack_from("<H", payload, 0)[0] if len(payload) >= 2 else 0
        req_opcode = payload[3] if len(payload) > 3 else 0
        reply = bytearray(251)
        struct.pack_into("<HBBBBBBI", reply, 0, (seq + 1) & 0xFFFF, payload[2] if len(payload) > 2 else 0,
                         129, 1, req_opcode, 0, 0, 0)
        reply[12] = 10                                             # FileNotFound
        self.mav.file_transfer_protocol_send(0, peer[0], peer[1], list(reply))
