"""ArduPlane's protocol facts (research/mavlink.md section 2): flight-mode
numbers, the MAVLink ids a companion and a vehicle use."""
from __future__ import annotations

# HEARTBEAT.custom_mode of ArduPlane (pymavlink's mode_mapping_apm)
PLANE_MODES = {
    "MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "TRAINING": 3, "ACRO": 4, "FBWA": 5, "FBWB": 6,
    "CRUISE": 7, "AUTOTUNE": 8, "AUTO": 10, "RTL": 11, "LOITER": 12, "TAKEOFF": 13,
    "AVOID_ADSB": 14, "GUIDED": 15, "INITIALISING": 16, "THERMAL": 24, "AUTOLAND": 26,
}
PLANE_MODE_NAMES = {v: k for k, v in PLANE_MODES.items()}

VEHICLE_COMPONENT = 1          # MAV_COMP_ID_AUTOPILOT1
COMPANION_COMPONENT = 191      # MAV_COMP_ID_ONBOARD_COMPUTER
ADSB_COMPONENT = 156           # MAV_COMP_ID_ADSB

# ArduPlane's GUIDED "slew" commands (MAV_CMD_GUIDED_CHANGE_*)
CMD_GUIDED_CHANGE_SPEED = 43000
CMD_GUIDED_CHANGE_ALTITUDE = 43001
CMD_GUIDED_CHANGE_HEADING = 43002
