"""The MAVLink endpoint of one simulated aircraft, acting as ArduPlane does.

What it implements, and where it knowingly differs from ArduPlane, is in
docs/sitl.md ("The MAVLink endpoint"), with the ArduPlane
behaviour it copies. It is polled by the SITL
loop on sim time: `poll(now)` drains the socket, answers, and sends the
streams that are due. All message times (`time_boot_ms`, SYSTEM_TIME) are
sim time, so a companion plans against an accelerated SITL at sim speed.
"""
from __future__ import annotations

import logging
import math
import struct
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from companion.link import signing
from companion.units import STANDARD_HPA, pressure_altitude, pressure_hpa
from companion.link.mavlink import ML, PLANE_MODE_NAMES, PLANE_MODES, connect, read_messages
from companion.types import MissionItem

from sitl.mavlink.adsb import (EMITTER_LIGHT, SQUAWK_VFR, AdsbConfig, AdsbReceiver, echo_icao, icao_for,
                               report_of)
from sitl.vehicle.autopilot import NAV_LAND, NAV_WAYPOINT
from sitl.vehicle.jsbsim_vehicle import JSBSimVehicle

log = logging.getLogger(__name__)

R = ML   # results and enums
ACCEPTED, DENIED, FAILED, UNSUPPORTED = (R.MAV_RESULT_ACCEPTED, R.MAV_RESULT_DENIED,
                                         R.MAV_RESULT_FAILED, R.MAV_RESULT_UNSUPPORTED)
DEFAULT_INTERVALS = {                    # s; message id -> interval, like ArduPlane's SRx_ defaults
    ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    ML.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    ML.MAVLINK_MSG_ID_VFR_HUD: 0.25,
    ML.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    ML.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    ML.MAVLINK_MSG_ID_GPS_RAW_INT: 0.5,
    ML.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    ML.MAVLINK_MSG_ID_WIND: 1.0,
    ML.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    ML.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
    ML.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
}
EKF_HEALTHY = (ML.EKF_ATTITUDE | ML.EKF_VELOCITY_HORIZ | ML.EKF_VELOCITY_VERT | ML.EKF_POS_HORIZ_REL
               | ML.EKF_POS_HORIZ_ABS | ML.EKF_POS_VERT_ABS | ML.EKF_PRED_POS_HORIZ_REL | ML.EKF_PRED_POS_HORIZ_ABS)
EKF_NO_GPS = ML.EKF_ATTITUDE | ML.EKF_VELOCITY_VERT | ML.EKF_POS_VERT_ABS     # dead reckoning: no absolute position
STREAM_GROUPS = {                        # REQUEST_DATA_STREAM ids -> messages
    ML.MAV_DATA_STREAM_EXTENDED_STATUS: (ML.MAVLINK_MSG_ID_SYS_STATUS, ML.MAVLINK_MSG_ID_GPS_RAW_INT,
                                         ML.MAVLINK_MSG_ID_MISSION_CURRENT),
    ML.MAV_DATA_STREAM_POSITION: (ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    ML.MAV_DATA_STREAM_EXTRA1: (ML.MAVLINK_MSG_ID_ATTITUDE,),
    ML.MAV_DATA_STREAM_EXTRA2: (ML.MAVLINK_MSG_ID_VFR_HUD,),
    ML.MAV_DATA_STREAM_EXTRA3: (ML.MAVLINK_MSG_ID_SYSTEM_TIME, ML.MAVLINK_MSG_ID_WIND),
}
SENSORS = (ML.MAV_SYS_STATUS_SENSOR_3D_GYRO | ML.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | ML.MAV_SYS_STATUS_SENSOR_3D_MAG | ML.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | ML.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | ML.MAV_SYS_STATUS_SENSOR_GPS
           | ML.MAV_SYS_STATUS_AHRS | ML.MAV_SYS_STATUS_SENSOR_RC_RECEIVER)
ADSB_FLAGS = (ML.ADSB_FLAGS_VALID_COORDS | ML.ADSB_FLAGS_VALID_ALTITUDE | ML.ADSB_FLAGS_VALID_HEADING
              | ML.ADSB_FLAGS_VALID_VELOCITY | ML.ADSB_FLAGS_VALID_CALLSIGN
              | ML.ADSB_FLAGS_VALID_SQUAWK | ML.ADSB_FLAGS_VERTICAL_VELOCITY_VALID)
FORCE_DISARM = 21196                     # ArduPilot's magic param2 for disarming in flight
MODES_FLOWN = ("GUIDED", "LOITER", "CIRCLE", "RTL", "AUTO")
# commands whose x/y are a location: a COMMAND_LONG carries degrees, read as degE7 (ArduPilot >= 4.5)
LOCATION_COMMANDS = (ML.MAV_CMD_DO_SET_HOME, ML.MAV_CMD_DO_SET_ROI_LOCATION, ML.MAV_CMD_DO_SET_ROI,
                     ML.MAV_CMD_DO_REPOSITION, 43003)
# the ArduPlane releases whose GUIDED altitude handling the endpoint copies (its AUTOPILOT_VERSION says which):
# 4.5 honours 43001's climb rate; 4.6 and 4.7 re-anchor the demand at the current altitude every loop,
# so a non-zero rate hardly moves the aircraft (ArduPilot issue #33846)
FIRMWARES = {"4.5": (4, 5, 7), "4.6": (4, 6, 2)}


def firmware_version(name: str) -> int:
    major, minor, patch = FIRMWARES[name]
    return (major << 24) | (minor << 16) | (patch << 8) | ML.FIRMWARE_VERSION_TYPE_OFFICIAL
MAX_MESSAGES_PER_POLL = 2000
ADSB_INTERVAL_S = 0.2                     # SRx_ADSB = 5: ADSB_VEHICLE messages a second, all targets together
# AP_ADSB keeps the tslc a report arrived with and sends it unchanged on every pass (it counts age
# only on arrival); a MAVLink receiver (uAvionix) or the Sagetech driver gives 0
RECEIVER_TSLC = 0
MAX_SIGNING_STREAMS = 16                  # ArduPilot's MAVLINK_MAX_SIGNING_STREAMS


@dataclass(frozen=True)
class EndpointConfig:
    watchdog_s: float = 5.0              # companion silent this long in GUIDED -> LOITER; 0 = off
    adsb: AdsbConfig = AdsbConfig()
    tlog: str | None = None              # path of the telemetry log, None = none
    signing_key: Path | None = None      # sign, and refuse unsigned or badly signed messages (as ArduPilot)
    firmware: str = "4.6"                # the ArduPlane release copied (FIRMWARES)
    mis_restart: int = 0                 # ArduPlane's MIS_RESTART: 1 = AUTO always starts the mission at item 1
    qnh_hpa: float = STANDARD_HPA        # the day's sea-level pressure: the baro's and transponders' readings
    geoid_m: float = 0.0                 # geoid height N: GNSS ellipsoid heights are MSL + N
    wind_settle_s: float = 30.0          # time constant of the wind estimate's convergence (0: the truth at once)
    gps_loss: tuple[float, float] | None = None    # (from s, for s): the GPS lost; the position sent frozen


@dataclass
class Stats:
    received: int = 0
    sent: int = 0
    bad_frames: int = 0
    unknown_messages: int = 0          # well-framed, but an id this dialect does not know
    commands: int = 0
    results: dict = field(default_factory=dict)     # MAV_RESULT name -> count
    watchdog_trips: int = 0


@dataclass
class _Upload:
    count: int
    items: list
    peer: tuple
    next_request_wall: float = 0.0
    retries: int = 0


def _finite(*values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


class VehicleEndpoint:
    """ArduPlane-like MAVLink for one JSBSimVehicle of a world."""

    def __init__(self, vehicle: JSBSimVehicle, world, url: str, sysid: int = 1,
                 config: EndpointConfig = EndpointConfig(), seed: int = 0,
                 epoch_unix_s: float | None = None, icao: int | None = None):
        self.vehicle = vehicle
        self.world = world
        self.url = url
        self.sysid = sysid
        self.config = config
        self.conn = connect(url, sysid, ML.MAV_COMP_ID_AUTOPILOT1)
        self.mav = self.conn.mav
        if config.signing_key is not None:
            signing.sign(self.conn, signing.load_key(config.signing_key), signing.now_timestamp())
        self.epoch = time.time() if epoch_unix_s is None else epoch_unix_s
        self.stats = Stats()
        self.intervals = dict(DEFAULT_INTERVALS)
        self._next_send: dict[int, float] = {}
        self._next_heartbeat_sim = 0.0
        self._next_heartbeat_wall = 0.0
        self._adsb = AdsbReceiver(config.adsb, np.random.default_rng([seed, 246]))
        self._adsb_seen: set[str] = set()
        self._adsb_pass: list[str] = []                 # targets still to send in this pass
        self._adsb_pass_started = -math.inf
        self._adsb_next_message = 0.0
        self._upload: _Upload | None = None
        self._signing_streams: set[tuple[int, int, int]] = set()
        self._started = world.time if world is not None else 0.0     # the estimator's start
        self._companion: tuple | None = None           # (sys, comp) that commands us
        self._companion_heard = (-math.inf, -math.inf)     # (sim, wall) of its last HEARTBEAT: the watchdog
        self._guided_since: tuple[float, float] | None = None
        self._watchdog_tripped_in_guided = False
        self._frozen = None                            # the sample a lost GPS keeps sending
        self.companion_heartbeats = 0                  # for the lockstep barrier
        self.lockstep = False                          # SYSTEM_TIME comes from the barrier only
        self._last_bad_log = -math.inf
        self.now = 0.0
        lim = vehicle.params.limits
        home_alt = vehicle.airport.field_elevation
        self.params = {                                 # name -> [value, min, max, int?]
            "AIRSPEED_MIN": [lim.airspeed_min, 5.0, 100.0, False],
            "AIRSPEED_MAX": [lim.airspeed_max, 5.0, 150.0, False],
            "AIRSPEED_CRUISE": [lim.airspeed_cruise, 5.0, 150.0, False],
            "ROLL_LIMIT_DEG": [math.degrees(lim.roll_limit), 5.0, 80.0, False],
            "WP_LOITER_RAD": [lim.loiter_radius, 10.0, 5000.0, False],
            "RTL_ALTITUDE": [lim.rtl_altitude_agl, 10.0, 5000.0, False],
            "ARMING_CHECK": [0, 0, 1 << 20, True],
            "SYSID_THISMAV": [sysid, 1, 255, True],
            "ADSB_TYPE": [1, 0, 10, True],
            "ADSB_ICAO_ID": [icao or icao_for(vehicle.id), 0, 0xFFFFFF, True],
            "AVD_ENABLE": [0, 0, 1, True],
            # the companion watchdog, as params/ardupilot/companion_watchdog.lua gives ArduPlane
            "CWD_ENABLE": [1 if config.watchdog_s > 0 else 0, 0, 1, True],
            "CWD_TIMEOUT": [config.watchdog_s if config.watchdog_s > 0 else 5.0, 0.1, 600.0, False],
            "CWD_ACTION": [PLANE_MODES["LOITER"], 0, 30, True],
            "CWD_COMPID": [ML.MAV_COMP_ID_ONBOARD_COMPUTER, 1, 255, True],
            "CWD_SYSID": [0, 0, 255, True],
            "MIS_RESTART": [config.mis_restart, 0, 1, True],
            # ArduPlane's, as the companion's pre-flight check reads them (their effects are the defaults here)
            "GUIDED_P": [5000.0, 0.0, 100000.0, False],     # cd of bank per rad of heading error
            "ARSPD_TYPE": [100, 0, 200, True],
            "ARSPD_USE": [1, 0, 2, True],
            "FLTMODE_GCSBLOCK": [0, 0, 1 << 20, True],
            "TECS_LAND_ARSPD": [vehicle.params.approach.approach_speed, -1.0, 100.0, False],
        }
        self._home = (vehicle.airport.frame.lat0_deg, vehicle.airport.frame.lon0_deg, home_alt)
        if vehicle.autopilot is not None:
            vehicle.autopilot.mis_restart = config.mis_restart
        self._tlog = open(config.tlog, "wb") if config.tlog else None
        self.mav.send_callback = self._sent
        self.mav.send_callback_args, self.mav.send_callback_kwargs = (), {}

    # -- plumbing -------------------------------------------------------------------
    def _stamp(self) -> bytes:
        return struct.pack(">Q", int((self.epoch + self.now) * 1e6))

    def _sent(self, msg) -> None:
        self.stats.sent += 1
        if self._tlog is not None:
            self._tlog.write(self._stamp() + msg.get_msgbuf())

    def signing_counts(self) -> dict | None:
        return signing.counts(self.conn) if self.config.signing_key is not None else None

    def close(self) -> None:
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        try:
            self.conn.close()
        except OSError:
            pass

    @property
    def boot_ms(self) -> int:
        return int(self.now * 1000) & 0xFFFFFFFF

    def _result(self, result: int) -> int:
        name = {ACCEPTED: "ACCEPTED", DENIED: "DENIED", FAILED: "FAILED",
                UNSUPPORTED: "UNSUPPORTED"}.get(result, str(result))
        self.stats.results[name] = self.stats.results.get(name, 0) + 1
        return result

    # -- the loop -------------------------------------------------------------------
    def poll(self, now: float) -> None:
        self.now = now
        try:
            messages = read_messages(self.conn, MAX_MESSAGES_PER_POLL)
        except (OSError, ValueError, struct.error, IndexError, TypeError) as exc:
            self._bad(f"receive failed: {exc}")
            messages = []
        for msg in messages:
            self._receive(msg)
        self._watchdog()
        self._resend_mission_request()
        self._send_streams()

    def restart_streams(self) -> None:
        """Send every stream (and a heartbeat) at the next poll, as if just booted."""
        self._next_send.clear()
        self._next_heartbeat_sim = self.now

    def sync_time(self) -> None:
        """Lockstep barrier: tell the companion the sim second it must answer."""
        self._send_once(ML.MAVLINK_MSG_ID_SYSTEM_TIME)
        interval = self.intervals.get(ML.MAVLINK_MSG_ID_SYSTEM_TIME)
        if interval:
            self._next_send[ML.MAVLINK_MSG_ID_SYSTEM_TIME] = self.now + interval

    def _bad(self, why: str) -> None:
        self.stats.bad_frames += 1
        wall = time.monotonic()
        if wall - self._last_bad_log > 5.0:            # log, but never flood the log
            log.warning("%s: malformed MAVLink (%d so far): %s", self.vehicle.id,
                        self.stats.bad_frames, why)
            self._last_bad_log = wall

    def _stream_ok(self, msg, peer) -> bool:
        """ArduPilot's table of signing streams: MAVLINK_MAX_SIGNING_STREAMS (16)
        (link id, system, component), shared by every channel, never pruned;
        a 17th is refused (MAVLINK_SIGNING_STATUS_TOO_MANY_STREAMS)."""
        stream = (msg._link_id, *peer)
        if stream in self._signing_streams:
            return True
        if len(self._signing_streams) >= MAX_SIGNING_STREAMS:
            self.stats.results["too_many_signing_streams"] = self.stats.results.get("too_many_signing_streams", 0) + 1
            return False
        self._signing_streams.add(stream)
        return True

    def _receive(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self._bad(getattr(msg, "reason", "bad data"))
            return
        if kind.startswith("UNKNOWN_"):
            self.stats.unknown_messages += 1
            return
        self.stats.received += 1
        if self._tlog is not None:
            self._tlog.write(self._stamp() + msg.get_msgbuf())
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        if peer[0] == self.sysid and peer[1] == ML.MAV_COMP_ID_AUTOPILOT1:
            return                                     # our own echo
        if self.config.signing_key is not None and getattr(msg, "_signed", False) and not self._stream_ok(msg, peer):
            return
        handler = getattr(self, "_on_" + kind, None)
        if handler is None:
            return
        if hasattr(msg, "target_system") and msg.target_system not in (0, self.sysid):
            return
        if hasattr(msg, "target_component") and msg.target_component not in (0, ML.MAV_COMP_ID_AUTOPILOT1):
            return
        try:
            handler(msg, peer)
        except (ValueError, TypeError, OverflowError, struct.error) as exc:
            self._bad(f"{kind} could not be handled: {exc}")

    def _watchdog(self) -> None:
        """What params/ardupilot/companion_watchdog.lua does on ArduPlane,
        with its CWD_ parameters: armed in GUIDED, CWD_TIMEOUT s without a
        HEARTBEAT from the companion (CWD_SYSID, 0 = ours; CWD_COMPID) since
        the later of its last one and the entry into GUIDED switch to the
        CWD_ACTION mode; never before the companion was first heard (GUIDED is
        then a ground station's). On the sim clock like the script (the firmware's
        millis), and here also on the wall clock: an accelerated SITL that is
        not in lockstep must not trip on a companion's ordinary latency."""
        p = self.params
        ap = self.vehicle.autopilot
        if ap.mode != "GUIDED" or not ap.armed:
            self._guided_since = None
            self._watchdog_tripped_in_guided = False
            return
        if self._guided_since is None:
            self._guided_since = (self.now, time.monotonic())
        if not p["CWD_ENABLE"][0] or self._watchdog_tripped_in_guided or self._companion_heard[0] == -math.inf:
            return
        sim0, wall0 = self._guided_since
        heard_sim, heard_wall = self._companion_heard
        since_sim, since_wall = max(sim0, heard_sim), max(wall0, heard_wall)
        limit = float(p["CWD_TIMEOUT"][0])
        if self.now - since_sim > limit and time.monotonic() - since_wall > limit:
            action = PLANE_MODE_NAMES.get(int(p["CWD_ACTION"][0]), "LOITER")
            log.warning("%s: companion silent for %.1f s in GUIDED: %s", self.vehicle.id, self.now - since_sim,
                        action)
            if ap.set_mode(action if action in MODES_FLOWN else "LOITER", self.vehicle.sample):
                self.stats.watchdog_trips += 1
                self._watchdog_tripped_in_guided = True
                self._send_status(ML.MAV_SEVERITY_CRITICAL,
                                  f"CWD: companion lost {self.now - since_sim:.1f} s in GUIDED: mode "
                                  f"{int(p['CWD_ACTION'][0])}")

    # -- messages in -----------------------------------------------------------------
    def _on_HEARTBEAT(self, msg, peer) -> None:
        if msg.type == ML.MAV_TYPE_ONBOARD_CONTROLLER and self._companion in (None, peer):
            self._companion = peer
        if peer == self._companion:
            self.companion_heartbeats += 1
        want_sys = int(self.params["CWD_SYSID"][0]) or self.sysid
        if msg.get_srcSystem() == want_sys and msg.get_srcComponent() == int(self.params["CWD_COMPID"][0]):
            self._companion_heard = (self.now, time.monotonic())
            self._watchdog_tripped_in_guided = False

    def _on_COMMAND_LONG(self, msg, peer) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        if msg.command in LOCATION_COMMANDS and _finite(p[4], p[5]):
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
        if not _finite(p[0], p[1]):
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
        if not _finite(p[0], p[1], p[2]):
            return DENIED
        if self._autopilot_mode() != "GUIDED":
            return FAILED
        if int(p[0]) != ML.SPEED_TYPE_AIRSPEED or p[0] != int(p[0]) or p[2] < 0:
            return DENIED
        if not self.params["AIRSPEED_MIN"][0] <= p[1] <= self.params["AIRSPEED_MAX"][0]:
            return DENIED
        g = self._guided(peer)
        g.airspeed, g.airspeed_accel = float(p[1]), float(p[2])
        return ACCEPTED

    def _cmd_GUIDED_CHANGE_ALTITUDE(self, frame, p, peer) -> int:
        if not _finite(p[2], p[6]):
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
        if not _finite(p[0], p[1], p[2]):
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
        if not _finite(p[0], p[1]):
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
        if not self.params["AIRSPEED_MIN"][0] <= speed <= self.params["AIRSPEED_MAX"][0]:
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
        if not _finite(p[1]) or point is None:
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
        if not _finite(lat, lon, z) or not (-90 <= lat <= 90 and -180 <= lon <= 180):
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
        if not _finite(p[0], p[1]):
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
        if not _finite(p[0], p[1]):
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
        if not _finite(p[0]):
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

    # -- parameters -------------------------------------------------------------------
    def _param_value(self, name: str) -> None:
        names = list(self.params)
        value, _, _, is_int = self.params[name]
        kind = ML.MAV_PARAM_TYPE_INT32 if is_int else ML.MAV_PARAM_TYPE_REAL32
        self.mav.param_value_send(name.encode(), float(value), kind, len(names), names.index(name))

    def _on_PARAM_REQUEST_LIST(self, msg, peer) -> None:
        for name in self.params:
            self._param_value(name)

    def _on_PARAM_REQUEST_READ(self, msg, peer) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if msg.param_index >= 0:
            names = list(self.params)
            if msg.param_index < len(names):
                self._param_value(names[msg.param_index])
        elif name in self.params:
            self._param_value(name)

    def _on_PARAM_SET(self, msg, peer) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if name not in self.params:
            self._send_status(ML.MAV_SEVERITY_WARNING, f"Unknown parameter {name}"[:50])
            return
        entry = self.params[name]
        if _finite(msg.param_value) and entry[1] <= msg.param_value <= entry[2] and name != "SYSID_THISMAV":
            entry[0] = int(msg.param_value) if entry[3] else float(msg.param_value)
            self._apply_params()
        self._param_value(name)                 # the (possibly unchanged) value, as ArduPilot replies

    def _apply_params(self) -> None:
        ap = self.vehicle.autopilot
        lim = replace(ap.p.limits,
                      airspeed_min=float(self.params["AIRSPEED_MIN"][0]),
                      airspeed_max=float(self.params["AIRSPEED_MAX"][0]),
                      airspeed_cruise=float(self.params["AIRSPEED_CRUISE"][0]),
                      roll_limit=math.radians(self.params["ROLL_LIMIT_DEG"][0]),
                      loiter_radius=float(self.params["WP_LOITER_RAD"][0]),
                      rtl_altitude_agl=float(self.params["RTL_ALTITUDE"][0]))
        ap.p = replace(ap.p, limits=lim)
        ap.mis_restart = int(self.params["MIS_RESTART"][0])

    # -- missions ----------------------------------------------------------------------
    def _on_MISSION_COUNT(self, msg, peer) -> None:
        if msg.mission_type != ML.MAV_MISSION_TYPE_MISSION:
            self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_UNSUPPORTED, msg.mission_type)
            return
        if msg.count == 0:
            self.vehicle.autopilot.set_mission([])
            self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_ACCEPTED, 0)
            return
        if msg.count > 700:
            self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_NO_SPACE, 0)
            return
        self._upload = _Upload(msg.count, [], peer)
        self._request_next_item()

    def _request_next_item(self) -> None:
        up = self._upload
        self.mav.mission_request_int_send(up.peer[0], up.peer[1], len(up.items), 0)
        up.next_request_wall = time.monotonic() + 1.0

    def _resend_mission_request(self) -> None:
        up = self._upload
        if up is None or time.monotonic() < up.next_request_wall:
            return
        up.retries += 1
        if up.retries > 5:
            log.warning("%s: mission upload abandoned at item %d of %d", self.vehicle.id,
                        len(up.items), up.count)
            self.mav.mission_ack_send(up.peer[0], up.peer[1], ML.MAV_MISSION_OPERATION_CANCELLED, 0)
            self._upload = None
            return
        self._request_next_item()

    def _mission_item(self, msg, peer, scale: float) -> None:
        if msg.current == 2:
            self._guided_waypoint(msg, peer, scale)
            return
        up = self._upload
        if up is None or peer != up.peer:
            return
        if msg.seq != len(up.items):
            self._request_next_item()                 # out of order: ask again for the one we need
            return
        ack = self._check_item(msg, scale)
        if ack != ML.MAV_MISSION_ACCEPTED:
            self.mav.mission_ack_send(peer[0], peer[1], ack, 0)
            self._upload = None
            return
        lat, lon = msg.x / scale, msg.y / scale
        if msg.frame in (ML.MAV_FRAME_GLOBAL_RELATIVE_ALT, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            alt = self._home[2] + msg.z
        else:
            alt = msg.z
        up.items.append(MissionItem(msg.seq, msg.command, lat, lon, alt,
                                    (msg.param1, msg.param2, msg.param3, msg.param4)))
        if len(up.items) == up.count:
            self.vehicle.autopilot.set_mission(up.items)
            self._upload = None
            self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_ACCEPTED, 0)
            log.info("%s: mission of %d items accepted", self.vehicle.id, up.count)
        else:
            self._request_next_item()

    def _check_item(self, msg, scale: float) -> int:
        if msg.frame not in (ML.MAV_FRAME_GLOBAL, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             ML.MAV_FRAME_GLOBAL_INT, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                             ML.MAV_FRAME_MISSION):
            return ML.MAV_MISSION_UNSUPPORTED_FRAME
        if msg.seq == 0:
            return ML.MAV_MISSION_ACCEPTED                  # item 0 is home, as in ArduPilot
        if msg.command in (NAV_WAYPOINT, NAV_LAND):
            if not _finite(msg.x, msg.y, msg.z):
                return ML.MAV_MISSION_INVALID_PARAM5_X
            lat, lon = msg.x / scale, msg.y / scale
            if not (-90 <= lat <= 90 and -180 <= lon <= 180) or (lat == 0 and lon == 0):
                return ML.MAV_MISSION_INVALID_PARAM5_X
            if not -1000 < msg.z < 20000:
                return ML.MAV_MISSION_INVALID_PARAM7
        return ML.MAV_MISSION_ACCEPTED

    def _on_MISSION_ITEM_INT(self, msg, peer) -> None:
        self._mission_item(msg, peer, 1e7)

    def _on_MISSION_ITEM(self, msg, peer) -> None:
        self._mission_item(msg, peer, 1.0)

    def _on_MISSION_REQUEST_LIST(self, msg, peer) -> None:
        self.mav.mission_count_send(peer[0], peer[1], len(self.vehicle.autopilot.mission), 0)

    def _on_MISSION_REQUEST_INT(self, msg, peer) -> None:
        items = self.vehicle.autopilot.mission
        if 0 <= msg.seq < len(items):
            it = items[msg.seq]
            pr = tuple(it.params) + (0.0,) * (4 - len(it.params))
            self.mav.mission_item_int_send(peer[0], peer[1], it.seq, ML.MAV_FRAME_GLOBAL_INT,
                                           it.command, 0, 1, *pr[:4], int(round(it.lat * 1e7)),
                                           int(round(it.lon * 1e7)), it.alt, 0)

    _on_MISSION_REQUEST = _on_MISSION_REQUEST_INT

    def _set_current(self, seq) -> int:
        ap = self.vehicle.autopilot
        if not _finite(seq) or seq != int(seq) or not 1 <= int(seq) < len(ap.mission):
            return DENIED
        ap.set_current(int(seq))
        return ACCEPTED

    def _cmd_DO_SET_MISSION_CURRENT(self, frame, p, peer) -> int:
        return self._set_current(p[0])

    def _on_MISSION_SET_CURRENT(self, msg, peer) -> None:
        if self._set_current(msg.seq) == ACCEPTED:
            self.mav.mission_current_send(msg.seq)

    def _on_MISSION_CLEAR_ALL(self, msg, peer) -> None:
        self.vehicle.autopilot.set_mission([])
        self.mav.mission_ack_send(peer[0], peer[1], ML.MAV_MISSION_ACCEPTED, 0)

    # -- messages out -------------------------------------------------------------------
    def _send_status(self, severity: int, text: str) -> None:
        self.mav.statustext_send(severity, text.encode()[:50])

    def _send_streams(self) -> None:
        wall = time.monotonic()
        if self.now >= self._next_heartbeat_sim or wall >= self._next_heartbeat_wall:
            self._send_heartbeat()
            self._next_heartbeat_sim = self.now + 1.0
            self._next_heartbeat_wall = wall + 1.0
        for mid, interval in self.intervals.items():
            if interval is None or (self.lockstep and mid == ML.MAVLINK_MSG_ID_SYSTEM_TIME):
                continue
            due = self._next_send.get(mid, 0.0)
            if self.now + 1e-6 >= due:
                self._send_once(mid)
                self._next_send[mid] = max(due + interval, self.now)
        self._send_traffic()

    def _send_heartbeat(self) -> None:
        ap = self.vehicle.autopilot
        base = (ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | ML.MAV_MODE_FLAG_STABILIZE_ENABLED)
        if ap.mode in ("GUIDED", "AUTO", "RTL", "LOITER", "CIRCLE"):
            base |= ML.MAV_MODE_FLAG_GUIDED_ENABLED
        if ap.mode == "AUTO":
            base |= ML.MAV_MODE_FLAG_AUTO_ENABLED
        if ap.armed:
            base |= ML.MAV_MODE_FLAG_SAFETY_ARMED
        if self.vehicle.crash is not None:
            state = ML.MAV_STATE_EMERGENCY
        else:
            state = ML.MAV_STATE_ACTIVE if ap.armed else ML.MAV_STATE_STANDBY
        self.mav.heartbeat_send(ML.MAV_TYPE_FIXED_WING, ML.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
                                PLANE_MODES[ap.mode], state)

    def _gps_lost(self) -> bool:
        loss = self.config.gps_loss
        return loss is not None and loss[0] <= self.now < loss[0] + loss[1]

    def _send_once(self, mid: int) -> bool:
        s, lost = self.vehicle.sample, self._gps_lost()
        if lost:
            # as ArduPilot does: the last position sent again with a fresh time ("we send stale data")
            s = self._frozen = self._frozen or s
        else:
            self._frozen = None
        mav = self.mav
        if mid == ML.MAVLINK_MSG_ID_EKF_STATUS_REPORT:
            mav.ekf_status_report_send(EKF_NO_GPS if lost else EKF_HEALTHY, 0.1, 0.1, 0.1, 0.1, 0.0)
        elif mid == ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            mav.global_position_int_send(self.boot_ms, int(round(s.lat * 1e7)), int(round(s.lon * 1e7)),
                                         int(round(s.alt * 1000)), int(round((s.alt - self._home[2]) * 1000)),
                                         _i16(s.vn * 100), _i16(s.ve * 100), _i16(s.vd * 100),
                                         int(round(math.degrees(s.yaw) * 100)) % 36000)
        elif mid == ML.MAVLINK_MSG_ID_ATTITUDE:
            mav.attitude_send(self.boot_ms, s.roll, s.pitch, math.remainder(s.yaw, 2 * math.pi),
                              s.p, s.q, s.r)
        elif mid == ML.MAVLINK_MSG_ID_VFR_HUD:
            mav.vfr_hud_send(s.cas, s.groundspeed, int(round(math.degrees(s.yaw))) % 360,
                             int(round(100 * s.throttle)), s.alt, s.climb)
        elif mid == ML.MAVLINK_MSG_ID_SYS_STATUS:
            mav.sys_status_send(SENSORS, SENSORS, SENSORS | ML.MAV_SYS_STATUS_GEOFENCE,
                                250, 12600, 1200, 80, 0, 0, 0, 0, 0, 0)
        elif mid == ML.MAVLINK_MSG_ID_SYSTEM_TIME:
            mav.system_time_send(int((self.epoch + self.now) * 1e6), self.boot_ms)
        elif mid == ML.MAVLINK_MSG_ID_GPS_RAW_INT:
            mav.gps_raw_int_send(int(self.now * 1e6), 3, int(round(s.lat * 1e7)), int(round(s.lon * 1e7)),
                                 int(round(s.alt * 1000)), 80, 120, int(round(s.groundspeed * 100)),
                                 int(round(math.degrees(s.course) * 100)) % 36000, 14,
                                 int(round((s.alt + self.config.geoid_m) * 1000)))
        elif mid == ML.MAVLINK_MSG_ID_SCALED_PRESSURE:
            mav.scaled_pressure_send(self.boot_ms, pressure_hpa(s.alt, self.config.qnh_hpa), 0.0, 2000)
        elif mid == ML.MAVLINK_MSG_ID_WIND:
            # ArduPlane's estimate, as Plane::send_wind gives it: the direction the wind comes from in
            # -180..180 deg, the speed; it converges from calm over the first minute of the flight
            # (a steady straight flight tells the estimator little), not the world's wind from t = 0
            we, wn = self.world.wind_en
            k = 1.0 - math.exp(-max(self.now - self._started, 0.0) / self.config.wind_settle_s) \
                if self.config.wind_settle_s > 0 else 1.0
            we, wn = k * we, k * wn
            mav.wind_send(math.degrees(math.atan2(-we, -wn)), math.hypot(we, wn), 0.0)
        elif mid == ML.MAVLINK_MSG_ID_MISSION_CURRENT:
            # the nav item AUTO flies, or will fly from (ArduPlane reports it in every mode)
            ap = self.vehicle.autopilot
            mav.mission_current_send(ap.nav.mission_index if ap.mode == "AUTO" else ap.start_index)
        elif mid == ML.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            mav.extended_sys_state_send(ML.MAV_VTOL_STATE_UNDEFINED, self._landed_state())
        elif mid == ML.MAVLINK_MSG_ID_HOME_POSITION:
            mav.home_position_send(int(round(self._home[0] * 1e7)), int(round(self._home[1] * 1e7)),
                                   int(round(self._home[2] * 1000)), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0,
                                   int(self.now * 1e6))
        elif mid == ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            caps = (ML.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | ML.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | ML.MAV_PROTOCOL_CAPABILITY_MISSION_INT | ML.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
            mav.autopilot_version_send(caps, firmware_version(self.config.firmware), 0, 0, 0, b"\0" * 8, b"\0" * 8, b"\0" * 8,
                                       0x1209, 0x5740, 0x5175000 + self.sysid, [0] * 18)
        elif mid == ML.MAVLINK_MSG_ID_HEARTBEAT:
            self._send_heartbeat()
        else:
            return False
        return True

    def _landed_state(self) -> int:
        ap = self.vehicle.autopilot
        if self.vehicle.on_ground:
            return ML.MAV_LANDED_STATE_ON_GROUND
        if ap.landing_phase in ("approach", "flare"):
            return ML.MAV_LANDED_STATE_LANDING
        return ML.MAV_LANDED_STATE_IN_AIR

    def _send_traffic(self) -> None:
        """Every other aircraft of the world, as this aircraft's receiver hears
        it, forwarded as ArduPilot's AP_ADSB does: one target per message at
        the ADSB_VEHICLE interval (SRx_ADSB, 5 a second by default), a new pass
        over the list at most once a second; so each target at most 1 Hz, and
        with many targets less often (25 at 5 a second: every 5 s). A target
        not heard again is sent again as it was, tslc unchanged, for 5 s."""
        if not self.params["ADSB_TYPE"][0]:
            return                      # no receiver configured: ArduPilot forwards nothing
        world, frame = self.world, self.vehicle.airport.frame
        present = set()
        for ac in world.aircraft.values():
            own = ac.id == self.vehicle.id
            if (own and not self.config.adsb.own_echo) or not ac.active or getattr(ac.fdm, "crash", None):
                continue
            present.add(ac.id)
            self._adsb.observe(self.now, ac.id, lambda fdm=ac.fdm: report_of(fdm, frame, world.wind_en))
        for ident in [i for i in self._adsb_seen if i not in present]:
            self._adsb.forget(ident)
            self._adsb_seen.discard(ident)
        self._adsb_seen |= present
        interval = self.intervals.get(ML.MAVLINK_MSG_ID_ADSB_VEHICLE, ADSB_INTERVAL_S)
        if interval is None or self.now < self._adsb_next_message:
            return
        table = self._adsb.table(self.now)
        self._adsb_pass = [i for i in self._adsb_pass if i in table]
        if not self._adsb_pass and self.now >= self._adsb_pass_started + 1.0 - 1e-6 and table:
            self._adsb_pass = sorted(table)
            self._adsb_pass_started = self.now
        if not self._adsb_pass:
            return
        ident = self._adsb_pass.pop(0)
        _, r = table[ident]
        self._adsb_next_message = self.now + interval
        ac = world.aircraft[ident]
        icao = echo_icao(ident) if ident == self.vehicle.id else (getattr(ac, "icao", None) or icao_for(ident))
        kind, alt = adsb_altitude(r.alt, self.config.adsb.altitude, self.config.qnh_hpa, self.config.geoid_m)
        self.mav.adsb_vehicle_send(
            icao, int(round(r.lat * 1e7)), int(round(r.lon * 1e7)), kind,
            int(round(alt * 1000)), int(round(math.degrees(r.course) * 100)) % 36000,
            min(int(round(r.groundspeed * 100)), 65535), _i16(r.climb * 100),
            ident.upper().encode()[:8], EMITTER_LIGHT, RECEIVER_TSLC, ADSB_FLAGS, SQUAWK_VFR)


def adsb_altitude(msl: float, kind: str, qnh_hpa: float, geoid_m: float) -> tuple[int, float]:
    """(altitude_type, altitude m) of a report from an aircraft at `msl`."""
    if kind == "pressure":
        return ML.ADSB_ALTITUDE_TYPE_PRESSURE_QNH, pressure_altitude(pressure_hpa(msl, qnh_hpa))
    return ML.ADSB_ALTITUDE_TYPE_GEOMETRIC, msl + geoid_m


def _i16(x: float) -> int:
    return int(max(-32768, min(32767, round(x))))

