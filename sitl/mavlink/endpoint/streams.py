"""Messages out: the heartbeat, the streams at their intervals (position,
attitude, VFR_HUD, wind, EKF, system time ...), and ADS-B out: the traffic
an ArduPlane with a receiver would report."""
from __future__ import annotations

import math
import time

from companion.link.mavlink import ML, PLANE_MODES
from companion.units import pressure_altitude, pressure_hpa
from sitl.mavlink.adsb import EMITTER_LIGHT, SQUAWK_VFR, echo_icao, icao_for, report_of
from sitl.mavlink.endpoint.config import (
    ADSB_FLAGS,
    ADSB_INTERVAL_S,
    EKF_HEALTHY,
    EKF_NO_GPS,
    RECEIVER_TSLC,
    SENSORS,
    firmware_version,
)


class Streams:
    """The endpoint's messages out (a part of VehicleEndpoint, over its state)."""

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
        if not self.params["ADSB_TYPE"].value:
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
