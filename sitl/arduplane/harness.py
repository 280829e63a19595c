"""The SITL's own MAVLink link to a firmware (its SERIAL1), as the equipment
beside an autopilot would have one: the ADS-B receiver's (component 156,
MAV_COMP_ID_ADSB) that feeds it traffic, and the ground crew's set-up before
the companion takes over (wait for the EKF, arm, set home on the field, the
starting mode). It also follows what the firmware says of itself (mode,
armed, STATUSTEXT) for the SITL's records. Every wait is on sim time.
"""
from __future__ import annotations

import logging
import math

from companion.link.mavlink import ML, PLANE_MODE_NAMES, PLANE_MODES, connect, read_messages

from sitl.arduplane.firmware import ArduPlaneError
from sitl.mavlink.adsb import EMITTER_LIGHT, SQUAWK_VFR, TrafficReport

log = logging.getLogger(__name__)
FORCE_ARM = 21196
RESEND_S = 1.0                    # sim s between tries of a set-up command
# what the EKF must have before the aircraft is handed over: attitude, velocity, absolute position
EKF_READY = (ML.EKF_ATTITUDE | ML.EKF_VELOCITY_HORIZ | ML.EKF_VELOCITY_VERT | ML.EKF_POS_HORIZ_ABS
             | ML.EKF_POS_VERT_ABS)
ADSB_FLAGS = (ML.ADSB_FLAGS_VALID_COORDS | ML.ADSB_FLAGS_VALID_ALTITUDE | ML.ADSB_FLAGS_VALID_HEADING
              | ML.ADSB_FLAGS_VALID_VELOCITY | ML.ADSB_FLAGS_VALID_CALLSIGN | ML.ADSB_FLAGS_VALID_SQUAWK
              | ML.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)


class Harness:
    def __init__(self, sysid: int, home: tuple[float, float, float], mode: str, heartbeat_within_s: float,
                 ready_within_s: float, arm: bool = True, params: dict[str, float] | None = None):
        if mode not in PLANE_MODES:
            raise ArduPlaneError(f"unknown ArduPlane mode {mode!r}")
        self.conn = connect("udpin:127.0.0.1:0", sysid, ML.MAV_COMP_ID_ADSB)
        self.sysid = sysid
        self.home = home                        # lat, lon, alt MSL the firmware's home is set to
        self.start_mode = mode
        self.arm = arm
        self.set_up_params = dict(params or {})    # set (and read back) before the hand-over
        self.heartbeat_within_s = heartbeat_within_s
        self.ready_within_s = ready_within_s
        self.mode: str | None = None
        self.armed = False
        self.heartbeats = 0
        self.version: int | None = None
        self.events: list[tuple[float, str]] = []     # (sim s, STATUSTEXT)
        self.ekf_flags = 0
        self.gps_fix = 0
        self.home_alt: float | None = None
        self.mission_current: int | None = None
        self.step = "heartbeat"                 # heartbeat, ekf, arm, home, params, set, mode, ready
        self._sent_at = -math.inf
        self._acked: dict[int, int] = {}
        self.injected = 0
        self.params: dict[str, float] = {}           # PARAM_VALUEs heard
        self.now = 0.0

    @property
    def port(self) -> int:
        return self.conn.port.getsockname()[1]

    @property
    def ready(self) -> bool:
        return self.step == "ready"

    # -- receiving ------------------------------------------------------------------------
    def poll(self, now: float) -> None:
        self.now = now
        for msg in read_messages(self.conn):
            kind = msg.get_type()
            if kind == "BAD_DATA" or msg.get_srcSystem() != self.sysid:
                continue
            if kind == "HEARTBEAT" and msg.get_srcComponent() == ML.MAV_COMP_ID_AUTOPILOT1:
                self.heartbeats += 1
                self.mode = PLANE_MODE_NAMES.get(msg.custom_mode, str(msg.custom_mode))
                self.armed = bool(msg.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "STATUSTEXT":
                text = msg.text.rstrip("\x00")
                self.events.append((round(now, 1), text))
                log.debug("firmware: %s", text)
            elif kind == "COMMAND_ACK":
                self._acked[msg.command] = msg.result
            elif kind == "EKF_STATUS_REPORT":
                self.ekf_flags = msg.flags
            elif kind == "GPS_RAW_INT":
                self.gps_fix = msg.fix_type
            elif kind == "HOME_POSITION":
                self.home_alt = msg.altitude / 1000.0
            elif kind == "MISSION_CURRENT":
                self.mission_current = msg.seq
            elif kind == "PARAM_VALUE":
                self.params[msg.param_id] = msg.param_value

    # -- the set-up ---------------------------------------------------------------------------
    def advance(self, now: float) -> bool:
        """One look at the set-up; True once the aircraft can be handed over."""
        self.poll(now)
        if self.step == "heartbeat":
            if self.heartbeats:
                for mid, interval in ((ML.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 1.0),
                                      (ML.MAVLINK_MSG_ID_GPS_RAW_INT, 1.0),
                                      (ML.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0)):
                    self._command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, mid, interval * 1e6)
                self.step = "ekf"
            elif now > self.heartbeat_within_s:
                raise ArduPlaneError(f"the ArduPlane SITL sent no heartbeat on SERIAL1 within "
                                     f"{self.heartbeat_within_s:.0f} s of simulated time (is SERIAL1_PROTOCOL "
                                     f"MAVLink and MAV_SYSID {self.sysid}?)")
        elif self.step == "ekf":
            if (self.ekf_flags & EKF_READY) == EKF_READY and self.gps_fix >= 3:
                self.step = "arm" if self.arm else "home"
            elif now > self.ready_within_s:
                raise ArduPlaneError(f"the ArduPlane SITL's EKF was not ready within {self.ready_within_s:.0f} s "
                                     f"of simulated time (GPS fix {self.gps_fix}, EKF flags {self.ekf_flags:#x})")
            elif now - self._sent_at > 5.0:             # a lost interval request is asked again
                self._command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 1e6)
                self._command(ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_GPS_RAW_INT, 1e6)
                self._sent_at = now
        elif self.step == "arm":
            if self._done(ML.MAV_CMD_COMPONENT_ARM_DISARM, lambda: self._command(
                    ML.MAV_CMD_COMPONENT_ARM_DISARM, 1, FORCE_ARM)) and self.armed:
                self.step = "home"
        elif self.step == "home":
            # after arming: arming may move an unlocked home to the aircraft; a set home is locked
            lat, lon, alt = self.home
            if self._done(ML.MAV_CMD_DO_SET_HOME, lambda: self.conn.mav.command_int_send(
                    self.sysid, ML.MAV_COMP_ID_AUTOPILOT1, ML.MAV_FRAME_GLOBAL, ML.MAV_CMD_DO_SET_HOME, 0, 0,
                    0, 0, 0, 0, int(round(lat * 1e7)), int(round(lon * 1e7)), alt)):
                self.step = "params"
        elif self.step == "params":
            # a script's parameters exist once it has started: set each until it reads back
            wrong = {k: v for k, v in self.set_up_params.items() if self.params.get(k) != v}
            if not wrong:
                self.step = "set"
            elif now - self._sent_at >= RESEND_S:
                for name, value in wrong.items():
                    self.set_param(name, value)
                self._sent_at = now
        elif self.step == "mode":
            if self._done(ML.MAV_CMD_DO_SET_MODE, lambda: self._command(
                    ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                    PLANE_MODES[self.start_mode])) and self.mode == self.start_mode:
                self.step = "ready"
                log.info("firmware ready at %.1f s: %s, %s", now, self.mode, "armed" if self.armed else "disarmed")
        return self.ready

    def set_mode(self, mode: str) -> None:
        self._command(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PLANE_MODES[mode])

    def ask_param(self, name: str) -> None:
        self.conn.mav.param_request_read_send(self.sysid, ML.MAV_COMP_ID_AUTOPILOT1, name.encode(), -1)

    def set_param(self, name: str, value: float) -> None:
        self.conn.mav.param_set_send(self.sysid, ML.MAV_COMP_ID_AUTOPILOT1, name.encode(), float(value),
                                     ML.MAV_PARAM_TYPE_REAL32)

    def enter_start_mode(self, now: float) -> None:
        """The last step of the set-up: the scenario's mode."""
        if self.step == "set":
            self.step = "mode"
            self._sent_at = -math.inf
            self.advance(now)

    def _command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(self.sysid, ML.MAV_COMP_ID_AUTOPILOT1, command, 0, *p)

    def _done(self, command: int, send) -> bool:
        """Send `command` every RESEND_S until ACCEPTED; refused is an error."""
        result = self._acked.get(command)
        if result == ML.MAV_RESULT_ACCEPTED:
            del self._acked[command]
            self._sent_at = -math.inf
            return True
        if result is not None and result not in (ML.MAV_RESULT_IN_PROGRESS, ML.MAV_RESULT_TEMPORARILY_REJECTED):
            name = ML.enums["MAV_RESULT"][result].name if result in ML.enums["MAV_RESULT"] else result
            name_cmd = ML.enums["MAV_CMD"][command].name if command in ML.enums["MAV_CMD"] else command
            said = "; ".join(t for _, t in self.events[-3:])
            raise ArduPlaneError(f"the ArduPlane SITL refused {name_cmd} during set-up: {name}"
                                 + (f" (it said: {said})" if said else ""))
        if self.now - self._sent_at >= RESEND_S:
            self._acked.pop(command, None)
            send()
            self._sent_at = self.now
        return False

    # -- traffic in -----------------------------------------------------------------------------
    def inject(self, icao: int, callsign: str, r: TrafficReport, altitude_type: int = ML.ADSB_ALTITUDE_TYPE_GEOMETRIC,
               altitude: float | None = None) -> None:
        """One report just heard by the receiver (tslc 0: it is new)."""
        alt = r.alt if altitude is None else altitude
        self.conn.mav.adsb_vehicle_send(
            icao, int(round(r.lat * 1e7)), int(round(r.lon * 1e7)), altitude_type, int(round(alt * 1000)),
            int(round(math.degrees(r.course) * 100)) % 36000, min(int(round(r.groundspeed * 100)), 65535),
            int(max(-32768, min(32767, round(r.climb * 100)))), callsign.upper().encode()[:8], EMITTER_LIGHT, 0,
            ADSB_FLAGS, SQUAWK_VFR)
        self.injected += 1

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass
