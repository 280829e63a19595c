"""The autopilot as the companion sees it over one MAVLink connection.

The companion is an onboard computer: it speaks with the autopilot's
system id (learned from its first heartbeat unless configured), component
191 (MAV_COMP_ID_ONBOARD_COMPUTER), and heartbeats as
MAV_TYPE_ONBOARD_CONTROLLER from the loop that does the work. On
connection it asks for the streams it needs (SET_MESSAGE_INTERVAL), the
home position and the autopilot's limits (parameters). Every message is
decoded into the domain (ownship, traffic, mode, wind, ACKs); malformed
frames, unknown ids and out-of-range or NaN fields are counted and
dropped, never fatal. Everything in and out goes to a tlog.
"""
from __future__ import annotations

import logging
import math
import struct
import time
from collections import Counter, deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

from ..geo import LocalFrame, wind_vector
from ..types import GuidedTargets, MissionItem
from .commander import MISSION_RETRIES, MISSION_TIMEOUT_S, Commander, MissionUpload
from .datum import AltitudeDatum
from . import signing
from .mavlink import ML, PLANE_MODE_NAMES, PLANE_MODES, LinkError, connect, read_messages
from .ownship import Ownship
from .traffic import AdsbReport, TrafficConfig, TrafficTable

log = logging.getLogger(__name__)

COMPANION_COMPONENT = ML.MAV_COMP_ID_ONBOARD_COMPUTER
STREAMS_HZ = {                       # what the companion asks the autopilot for
    ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    ML.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    ML.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    ML.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    ML.MAVLINK_MSG_ID_WIND: 1.0,
    ML.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    ML.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,    # confirms the handover's landing item if its ACK is lost
    # ArduPilot forwards one target per message and starts a new pass over its list at most once
    # a second: this interval is the total rate, so ask for plenty (each target still <= 1 Hz)
    ML.MAVLINK_MSG_ID_ADSB_VEHICLE: 20.0,
    # the ownship's static pressure and GNSS heights: traffic altitudes onto its datum (link.datum)
    ML.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
    ML.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    # the EKF's own verdict on its position: a GPS lost in flight leaves the position frozen (or
    # drifting on dead reckoning) while GLOBAL_POSITION_INT keeps coming with fresh times
    ML.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
}
EKF_POSITION_OK = ML.EKF_POS_HORIZ_ABS | ML.EKF_VELOCITY_HORIZ
EKF_BAD = ML.EKF_UNINITIALIZED | getattr(ML, "EKF_GPS_GLITCHING", 0)
# streams watched for their rate: a ground station sharing the companion's port that sends
# REQUEST_DATA_STREAM resets them to its own rates (ArduPilot: unless MAVn_OPTIONS bit 2 is set)
WATCHED_STREAMS = {ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT", ML.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE"}
RATE_WINDOW_S = 5.0           # vehicle s over which a stream's rate is judged
SLOW_FRACTION = 0.5           # below this part of the asked rate: slow
# the limits, by their names since ArduPlane 4.5 and before (ARSPD_FBW_*, LIM_ROLL_CD in cdeg)
LIMIT_PARAMS = ("AIRSPEED_MIN", "AIRSPEED_MAX", "ROLL_LIMIT_DEG", "ARSPD_FBW_MIN", "ARSPD_FBW_MAX",
                "LIM_ROLL_CD", "ADSB_ICAO_ID")
# ArduPlane's heartbeat types (a QuadPlane reports one of the VTOL types), whichever this dialect names
PLANE_TYPES = (ML.MAV_TYPE_FIXED_WING,) + tuple(getattr(ML, n) for n in dir(ML) if n.startswith("MAV_TYPE_VTOL_"))
NON_VEHICLES = (ML.MAV_TYPE_GCS, ML.MAV_TYPE_ONBOARD_CONTROLLER, ML.MAV_TYPE_GIMBAL,
                ML.MAV_TYPE_ADSB, ML.MAV_TYPE_CAMERA)
CLOCK_REBOOT_S = 5.0                 # the vehicle clock jumping back this far: a reboot
TICK_FALLBACK_S = 3.0                # no SYSTEM_TIME for this long: tick on the position's time


@dataclass(frozen=True)
class LinkConfig:
    url: str
    system: int = 0                  # 0 = the autopilot's own system id
    target_system: int = 0           # 0 = the first autopilot heard
    ack_timeout_s: float = 1.0
    retries: int = 2
    tlog: Path | None = None
    signing_key: Path | None = None  # MAVLink 2 signing with this key file (companion.link.signing)
    altitude_lead_s: float = 6.0     # how far ahead the moving altitude target leads a climb (link.altitude)


class MavlinkVehicle:
    """One autopilot. `clock` is wall time (link timeouts); the vehicle's own
    clock comes from its messages."""

    def __init__(self, config: LinkConfig, frame: LocalFrame, field_elevation: float,
                 traffic: TrafficConfig = TrafficConfig(), clock: Callable[[], float] = time.monotonic):
        self.config = config
        self.frame = frame
        self.clock = clock
        self.stats: Counter = Counter()
        self.ownship = Ownship(frame)
        self.datum = AltitudeDatum()
        self._arrivals: dict[int, deque] = {mid: deque() for mid in WATCHED_STREAMS}   # vehicle times
        self.streams_asked_at: float | None = None      # vehicle time of the latest stream request
        self.traffic = TrafficTable(frame, field_elevation, traffic)
        self.target: tuple[int, int] | None = None
        self.mode: str | None = None
        self.armed = False
        self.landed_state: int | None = None
        self.heartbeat_wall: float | None = None
        self.heartbeats = 0
        self.home_alt: float | None = None
        self.wind_en: tuple[float, float] | None = None
        self.wind_t: float | None = None
        self.vehicle_time: float | None = None
        self.params: dict[str, float] = {}
        self.heard: Counter = Counter()      # messages from our autopilot, by type
        self.vehicle_type: int | None = None  # its HEARTBEAT's MAV_TYPE
        self.gps: tuple[int, int] | None = None   # GPS_RAW_INT (fix type, satellites)
        self.statustexts: deque = deque(maxlen=20)
        self.upload: MissionUpload | None = None
        self._ticks: deque[float] = deque()
        self._last_tick: float | None = None
        self._system_time_at: float | None = None
        self._first_position_at: float | None = None    # while no SYSTEM_TIME has come
        self._mission_current: int | None = None
        self._tlog = None
        self.conn = None
        self.commander: Commander | None = None
        self._key = signing.load_key(config.signing_key) if config.signing_key else None
        self._stamps = signing.TimestampStore(config.signing_key, clock) if config.signing_key else None
        self._signing_base: Counter = Counter()     # counts of connections closed before this one
        self.open()

    # -- connection ---------------------------------------------------------------------
    def open(self) -> None:
        cfg = self.config
        previous = self.conn
        self.conn = connect(cfg.url, cfg.system or 1, COMPANION_COMPONENT)
        if self._key is not None:        # on a reconnection too, never below what was sent before
            start = self._stamps.initial()
            if previous is not None:
                self._signing_base.update(signing.counts(previous))
                start = max(start, previous.mav.signing.timestamp + 1)
            signing.sign(self.conn, self._key, start)
        if self._tlog is None and cfg.tlog is not None:
            cfg.tlog.parent.mkdir(parents=True, exist_ok=True)
            self._tlog = open(cfg.tlog, "ab")
        self.conn.mav.send_callback = self._sent
        self.conn.mav.send_callback_args, self.conn.mav.send_callback_kwargs = (), {}
        if self.target is not None and not cfg.system:
            self.conn.mav.srcSystem = self.target[0]     # the id learned from the autopilot, kept
        if self.commander is None:
            ts, tc = self.target or (cfg.target_system or 1, ML.MAV_COMP_ID_AUTOPILOT1)
            self.commander = Commander(self.conn.mav, ts, tc, self.clock, cfg.ack_timeout_s, cfg.retries,
                                       cfg.altitude_lead_s)
        else:                    # a reconnection keeps the counts, the limits and what is pending
            self.commander.mav = self.conn.mav
        if self.upload is not None:
            self.upload.mav = self.conn.mav

    def reconnect(self) -> None:
        """Close and reopen the connection (a serial device that went away, a
        socket in a bad state); the picture is kept."""
        log.warning("reconnecting to %s", self.config.url)
        self.stats["reconnects"] += 1
        try:
            self.conn.close()
        except OSError:
            pass
        try:
            self.open()
        except LinkError as exc:
            log.warning("%s", exc)

    def close(self) -> None:
        if self._key is not None:
            self._stamps.save(self.conn.mav.signing.timestamp, force=True)
        try:
            self.conn.close()
        except OSError:
            pass
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None

    def _stamp(self) -> bytes:
        return struct.pack(">Q", int(time.time() * 1e6))

    def _sent(self, msg) -> None:
        self.stats["sent"] += 1
        if self._tlog is not None:
            self._tlog.write(self._stamp() + msg.get_msgbuf())

    def flush(self) -> None:
        if self._tlog is not None:
            self._tlog.flush()

    # -- the picture ---------------------------------------------------------------------
    @property
    def reboots(self) -> int:
        return self.stats["vehicle_reboots"]

    def mission_current(self) -> int | None:
        """The item AUTO flies (MISSION_CURRENT), as the vehicle last said."""
        return self._mission_current

    def heartbeat_age(self) -> float | None:
        return None if self.heartbeat_wall is None else self.clock() - self.heartbeat_wall

    def take_tick(self) -> float | None:
        """The vehicle time to act at, once per vehicle second (in a lockstep
        SITL the sim waits for the heartbeat that follows): the newest tick,
        or the newest vehicle time when the companion fell behind."""
        if not self._ticks:
            return None
        t = max(self._ticks[-1], self.vehicle_time or 0.0)
        self._ticks.clear()
        return t

    def wind(self) -> tuple[float, float]:
        """The autopilot's wind estimate (calm until one arrives)."""
        return self.wind_en or (0.0, 0.0)

    # -- receiving -------------------------------------------------------------------------
    def poll(self, timeout_s: float = 0.0) -> int:
        """Read and decode everything waiting (after waiting up to `timeout_s`
        for something to arrive); retry commands that went unanswered."""
        try:
            if timeout_s > 0 and hasattr(self.conn, "select"):
                self.conn.select(timeout_s)
            messages = read_messages(self.conn)
        except (OSError, ValueError, struct.error) as exc:
            self.stats["receive_errors"] += 1
            log.debug("receive failed: %s", exc)
            messages = []
        for msg in messages:
            self._receive(msg)
        if self._key is not None:
            self._stamps.save(self.conn.mav.signing.timestamp)
            for k, n in signing.counts(self.conn).items():
                if n or k in self.stats:
                    self.stats[f"signing.{k}"] = n + self._signing_base[k]
        self.commander.poll()
        if self.upload is not None:
            self.upload.poll()
        return len(messages)

    def settle(self, timeout_s: float) -> None:
        """After acting on a tick: let the exchanges that go one message per
        answer (queued set-up commands, a mission upload) run to their end
        before the heartbeat that closes the second, at most `timeout_s`
        of wall time. A lockstep SITL then handles all of them in this
        second, whatever the load on the machine."""
        deadline = self.clock() + timeout_s
        while self._exchanging() and self.clock() < deadline:
            self.poll(0.002)

    def _exchanging(self) -> bool:
        return bool(self.commander.queue) or (self.upload is not None and self.upload.state == "uploading")

    def _receive(self, msg) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.stats["bad_frames"] += 1
            return
        if kind.startswith("UNKNOWN_"):
            self.stats["unknown_messages"] += 1
            return
        self.stats["received"] += 1
        if self._tlog is not None:
            self._tlog.write(self._stamp() + msg.get_msgbuf())
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT" and self.target is None:
            self._adopt(msg, src)
        if self.target is None or src[0] != self.target[0]:
            return                          # another system: not our autopilot
        if hasattr(msg, "target_system") and msg.target_system not in (0, self.conn.mav.srcSystem):
            return
        self.heard[kind] += 1
        handler = getattr(self, "_on_" + kind, None)
        if handler is None:
            return
        try:
            handler(msg, src)
        except (ValueError, TypeError, OverflowError, struct.error) as exc:
            self.stats["bad_values"] += 1
            self.stats[f"bad_values.{kind}"] += 1
            log.debug("%s refused: %s", kind, exc)

    def _adopt(self, msg, src) -> None:
        """The first autopilot heard (or the configured one) is ours."""
        cfg = self.config
        if msg.type in NON_VEHICLES or msg.autopilot == ML.MAV_AUTOPILOT_INVALID:
            return
        if cfg.target_system and src[0] != cfg.target_system:
            return
        self.target = src
        if not cfg.system:
            self.conn.mav.srcSystem = src[0]
        self.commander.target = src
        log.info("autopilot: system %d component %d", *src)

    def _on_HEARTBEAT(self, msg, src) -> None:
        if src != self.target:
            return
        self.heartbeat_wall = self.clock()
        self.heartbeats += 1
        self.vehicle_type = int(msg.type)
        before = self.mode
        if msg.type in PLANE_TYPES and msg.base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self.mode = PLANE_MODE_NAMES.get(msg.custom_mode, f"MODE{msg.custom_mode}")
        else:
            self.mode = f"MODE{msg.custom_mode}"
        self.armed = bool(msg.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED)
        if self.mode != before and self.commander is not None:
            self.commander.altitude.reset()      # the autopilot cleared its targets (Mode::enter)

    def _clock(self, time_boot_ms: int) -> float:
        t = time_boot_ms / 1000.0
        if self.vehicle_time is not None and t < self.vehicle_time - CLOCK_REBOOT_S:
            log.warning("the vehicle clock went back from %.0f s to %.0f s: the autopilot rebooted",
                        self.vehicle_time, t)
            self.stats["vehicle_reboots"] += 1
            self.ownship.reset()
            self.traffic.tracks.clear()
            self._last_tick, self._system_time_at, self._first_position_at = None, None, None
            self.vehicle_time = t
        self.vehicle_time = t if self.vehicle_time is None else max(self.vehicle_time, t)
        return t

    def _tick(self, t: float) -> None:
        if self._last_tick is None or t >= self._last_tick + 1.0 - 1e-6:
            self._last_tick = math.floor(t + 1e-6)
            self._ticks.append(t)

    def _on_SYSTEM_TIME(self, msg, src) -> None:
        t = self._clock(msg.time_boot_ms)
        self._system_time_at = t
        self._tick(t)

    def _on_GLOBAL_POSITION_INT(self, msg, src) -> None:
        lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
        if not (-90 <= lat <= 90 and -180 <= lon <= 180) or (msg.lat == 0 and msg.lon == 0):
            raise ValueError(f"position out of range ({lat}, {lon})")
        t = self._clock(msg.time_boot_ms)
        self._arrived(ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, t)
        self.ownship.on_position(t, lat, lon, msg.alt / 1000.0, msg.relative_alt / 1000.0,
                                 msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0)
        # relative_alt is above home as the autopilot has it now (home moves when it re-arms or reboots)
        self.home_alt = self.ownship.fix.home_alt
        # no SYSTEM_TIME (yet, or for a while): tick on the position's time, but only
        # after waiting for one as long, so a vehicle that sends it is ticked by it alone
        if self._system_time_at is None and self._first_position_at is None:
            self._first_position_at = t
        since = self._system_time_at if self._system_time_at is not None else self._first_position_at
        if t - since > TICK_FALLBACK_S:
            self._tick(t)

    def _arrived(self, mid: int, t: float) -> None:
        times = self._arrivals[mid]
        times.append(t)
        if len(times) > 4 * RATE_WINDOW_S * STREAMS_HZ[mid]:
            times.popleft()

    def _on_ATTITUDE(self, msg, src) -> None:
        values = (msg.roll, msg.pitch, msg.yaw, msg.pitchspeed, msg.yawspeed)
        if not all(math.isfinite(v) for v in values):
            raise ValueError("ATTITUDE with a non-finite field")
        t = self._clock(msg.time_boot_ms)
        self._arrived(ML.MAVLINK_MSG_ID_ATTITUDE, t)
        self.ownship.on_attitude(t, msg.roll, msg.pitch, msg.yaw, msg.pitchspeed, msg.yawspeed)

    def _on_VFR_HUD(self, msg, src) -> None:
        if not math.isfinite(msg.airspeed) or not 0 <= msg.airspeed < 200:
            raise ValueError(f"VFR_HUD airspeed {msg.airspeed!r}")
        self.ownship.airspeed = msg.airspeed

    def _on_WIND(self, msg, src) -> None:
        if not (math.isfinite(msg.direction) and math.isfinite(msg.speed)) or not 0 <= msg.speed < 80:
            raise ValueError(f"WIND {msg.direction!r} deg at {msg.speed!r} m/s")
        self.wind_en = wind_vector(math.radians(msg.direction), msg.speed)
        self.wind_t = self.vehicle_time

    def _on_HOME_POSITION(self, msg, src) -> None:
        if not -1000 < msg.altitude / 1000.0 < 10000:
            raise ValueError(f"home altitude {msg.altitude} mm")
        if self.ownship.fix is None:              # until positions arrive (they carry home too)
            self.home_alt = msg.altitude / 1000.0

    def _on_GPS_RAW_INT(self, msg, src) -> None:
        self.gps = (int(msg.fix_type), int(msg.satellites_visible))
        if msg.fix_type >= 3:                   # (no ellipsoid height: 0, which the datum passes over)
            self.datum.on_gps(msg.alt / 1000.0, getattr(msg, "alt_ellipsoid", 0) / 1000.0)

    def _on_EKF_STATUS_REPORT(self, msg, src) -> None:
        ok = (msg.flags & EKF_POSITION_OK) == EKF_POSITION_OK and not msg.flags & EKF_BAD
        if ok != self.ownship.position_trusted:
            log.warning("the autopilot's EKF %s its position (flags %#x)", "has" if ok else "has lost", msg.flags)
            self.stats["ekf_position_lost" if not ok else "ekf_position_back"] += 1
        self.ownship.position_trusted = ok

    def _on_MISSION_CURRENT(self, msg, src) -> None:
        self._mission_current = int(msg.seq)

    def _on_EXTENDED_SYS_STATE(self, msg, src) -> None:
        self.landed_state = msg.landed_state

    def _on_SCALED_PRESSURE(self, msg, src) -> None:
        self.datum.on_pressure(msg.press_abs, self.ownship.fix.alt if self.ownship.fix is not None else None)

    def _on_ADSB_VEHICLE(self, msg, src) -> None:
        r = adsb_report(msg)
        r = replace(r, alt=self.datum.to_msl(r.alt, r.geometric), reported_alt=r.alt)
        t = self.vehicle_time if self.vehicle_time is not None else 0.0
        own = self.ownship.fix
        if own is None:
            self.traffic.ingest(r, t)
        else:
            trail = self.ownship.history.recent(r.tslc + self.traffic.config.echo_latency_s + 2.0)
            self.traffic.ingest(r, t, (own.east, own.north, own.alt), (own.ve, own.vn, own.vu), trail)

    def _on_STATUSTEXT(self, msg, src) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
        self.statustexts.append((self.vehicle_time, int(msg.severity), text.rstrip("\x00")))
        log.info("autopilot says: %s", text.rstrip("\x00"))

    def _on_COMMAND_ACK(self, msg, src) -> None:
        if getattr(msg, "target_component", 0) not in (0, COMPANION_COMPONENT):
            return
        self.commander.on_ack(msg.command, msg.result)

    def _on_MISSION_REQUEST_INT(self, msg, src) -> None:
        if self.upload is not None:
            self.upload.on_request(msg.seq)

    _on_MISSION_REQUEST = _on_MISSION_REQUEST_INT

    def _on_MISSION_ACK(self, msg, src) -> None:
        if self.upload is not None:
            self.upload.on_ack(msg.type)

    def _on_PARAM_VALUE(self, msg, src) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
        name = name.rstrip("\x00")
        if not math.isfinite(msg.param_value):
            raise ValueError(f"parameter {name} = {msg.param_value!r}")
        self.params[name] = float(msg.param_value)
        lim = self.commander.limits
        if name in ("AIRSPEED_MIN", "ARSPD_FBW_MIN"):
            lim.airspeed_min = msg.param_value
        elif name in ("AIRSPEED_MAX", "ARSPD_FBW_MAX"):
            lim.airspeed_max = msg.param_value
        elif name == "ROLL_LIMIT_DEG" and 5 <= msg.param_value <= 80:
            lim.roll_limit = math.radians(msg.param_value)
        elif name == "LIM_ROLL_CD" and 500 <= msg.param_value <= 8000:
            lim.roll_limit = math.radians(msg.param_value / 100.0)
        elif name == "ADSB_ICAO_ID" and 0 < msg.param_value <= 0xFFFFFF and self.traffic.config.own_icao is None:
            self.traffic.config = replace(self.traffic.config, own_icao=int(msg.param_value))

    # -- sending ---------------------------------------------------------------------------
    def heartbeat(self, system_status: int = ML.MAV_STATE_ACTIVE) -> None:
        self.conn.mav.heartbeat_send(ML.MAV_TYPE_ONBOARD_CONTROLLER, ML.MAV_AUTOPILOT_INVALID, 0, 0,
                                     system_status)

    def statustext(self, severity: int, text: str) -> None:
        """A STATUSTEXT; a text longer than 50 bytes goes as MAVLink 2 chunks of one id."""
        data = text.encode("ascii", "replace")
        chunks = [data[i:i + 50] for i in range(0, len(data), 50)] or [b""]
        if len(chunks) == 1:
            self.conn.mav.statustext_send(severity, chunks[0])
            return
        self._text_id = getattr(self, "_text_id", 0) % 65535 + 1
        for seq, chunk in enumerate(chunks):
            self.conn.mav.statustext_send(severity, chunk, self._text_id, seq)

    def request_streams(self) -> None:
        """Ask for the streams, the home position and the limits (again after
        a reconnection: an autopilot that rebooted forgets them)."""
        c = self.commander
        self.streams_asked_at = self.vehicle_time
        for msg_id, hz in STREAMS_HZ.items():
            c.queue_long(ML.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        c.queue_long(ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_HOME_POSITION)
        self.request_params(LIMIT_PARAMS)

    def slow_streams(self, t: float) -> dict[str, float]:
        """The watched streams arriving at less than half the rate asked for
        over the last RATE_WINDOW_S vehicle seconds (name -> Hz), once they
        have had that long since the request."""
        asked = self.streams_asked_at
        if asked is None or t - asked < 2 * RATE_WINDOW_S:
            return {}
        slow = {}
        for mid, name in WATCHED_STREAMS.items():
            times = self._arrivals[mid]
            while times and times[0] <= t - RATE_WINDOW_S:
                times.popleft()
            rate = len(times) / RATE_WINDOW_S
            if rate < SLOW_FRACTION * STREAMS_HZ[mid]:
                slow[name] = rate
        return slow

    def request_params(self, names) -> None:
        """Ask for parameters by name (their PARAM_VALUEs land in `params`)."""
        ts, tc = self.target or self.commander.target
        for name in names:
            self.conn.mav.param_request_read_send(ts, tc, name.encode(), -1)

    def send_targets(self, targets: GuidedTargets) -> None:
        home = self.home_alt if self.home_alt is not None else 0.0
        alt = self.ownship.fix.alt if self.ownship.fix is not None else None
        self.commander.send_targets(targets, home, alt, self.vehicle_time or 0.0)

    def set_mode(self, name: str) -> None:
        self.commander.set_mode(PLANE_MODES[name])

    def set_current_item(self, seq: int) -> None:
        self.commander.set_current_item(seq)

    def set_auto_airspeed(self, eas: float) -> None:
        self.commander.set_auto_airspeed(eas)

    def upload_mission(self, items: list[MissionItem]) -> None:
        ts, tc = self.target or self.commander.target
        # a slow link's configured patience applies to the mission protocol too, never below its own
        cfg = self.config
        self.upload = MissionUpload(self.conn.mav, ts, tc, items, self.clock,
                                    timeout_s=max(MISSION_TIMEOUT_S, cfg.ack_timeout_s),
                                    retries=max(MISSION_RETRIES, cfg.retries), home_alt=self.home_alt)

    @property
    def mission_state(self) -> str | None:
        return None if self.upload is None else self.upload.state


def adsb_report(msg) -> AdsbReport:
    """An ADSB_VEHICLE in SI units (deg, m, rad, m/s): validated by the traffic table."""
    callsign = msg.callsign if isinstance(msg.callsign, str) else msg.callsign.decode("ascii", "replace")
    return AdsbReport(int(msg.ICAO_address), callsign.strip("\x00 "), msg.lat * 1e-7, msg.lon * 1e-7,
                      msg.altitude / 1000.0, msg.altitude_type == ML.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                      math.radians(msg.heading / 100.0), msg.hor_velocity / 100.0, msg.ver_velocity / 100.0,
                      int(msg.flags), int(msg.tslc), int(msg.emitter_type))
