"""The endpoint's constants and its configuration: what ArduPlane streams by
default, the firmware releases copied, and what a scenario may set."""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

from companion.link.mavlink import ML
from companion.units import STANDARD_HPA
from sitl.mavlink.adsb import AdsbConfig

log = logging.getLogger("sitl.mavlink.endpoint")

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
class Upload:
    count: int
    items: list
    peer: tuple
    next_request_wall: float = 0.0
    retries: int = 0


def finite(*values) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)
