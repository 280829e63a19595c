"""The loop's states, its configuration and the flight a killed companion
left (what the loop is, not what it does)."""
from __future__ import annotations

import enum
from dataclasses import dataclass

from ...link.mavlink import ML

# LANDED is stopped: on the ground and slower than this (m/s). At 2 m/s, with the brakes eased
# near the stop, the companion called it landed (and exited) while the aircraft still rolled
STOPPED_MPS = 0.5
STREAM_REASK_S = 10.0          # vehicle s between two requests of streams that arrive too slowly
# the runway is chosen from the autopilot's wind estimate at engagement, and ArduPlane's estimate
# converges over the first minutes (a straight flight tells it little): while the aircraft is still
# this far from the field, a runway with this much more headwind is taken instead
RUNWAY_RECHOICE_M = 5000.0
RUNWAY_RECHOICE_HEADWIND = 1.5     # m/s (3 kt)


class State(enum.Enum):
    CONNECTING = "CONNECTING"
    WAITING = "WAITING"
    FLYING = "FLYING"
    LANDING = "LANDING"
    LANDED = "LANDED"
    STANDBY = "STANDBY"
    FAILSAFE = "FAILSAFE"


HEARTBEAT_STATUS = {State.CONNECTING: ML.MAV_STATE_STANDBY, State.WAITING: ML.MAV_STATE_STANDBY,
                    State.FLYING: ML.MAV_STATE_ACTIVE, State.LANDING: ML.MAV_STATE_ACTIVE,
                    State.LANDED: ML.MAV_STATE_STANDBY, State.STANDBY: ML.MAV_STATE_STANDBY,
                    State.FAILSAFE: ML.MAV_STATE_CRITICAL}


@dataclass(frozen=True)
class PreviousFlight:
    """A flight a killed companion left unfinished (companion.app.restart)."""
    folder: str
    state: str                           # FLYING | LANDING when it was killed
    runway: str
    t: float                             # its last vehicle second


@dataclass(frozen=True)
class LoopConfig:
    engage: str = "on_guided"            # "on_guided" | "at_start"
    after_link_loss: str = "resume"      # "resume" | "standby"
    after_restart: str = "resume"        # "resume" | "standby": a killed companion's flight picked up
    restart_window_s: float = 600.0      # vehicle s: a previous flight's last second at most this long ago
    watchdog_grace_s: float = 10.0       # vehicle s after coming back (link, restart) to a vehicle still in
                                         # GUIDED: its companion-loss watchdog's LOITER may still come
    resume_from: tuple[str, ...] = ("LOITER",)   # the holding mode a companion-loss watchdog uses
    runway: str | None = None            # None: the runway the wind favours, chosen at engagement
    heartbeat_timeout_s: float = 3.0     # wall s without the autopilot's heartbeat: link lost
    reconnect_after_s: float = 5.0       # ... and the connection reopened every this many s
    ownship_stale_s: float = 2.0         # vehicle s without a position: stale
    wind_wait_s: float = 3.0             # vehicle s to wait for the autopilot's wind before engaging
    settle_s: float = 0.5                # wall s a tick may wait for set-up exchanges to finish
    refusals_to_standby: int = 3         # GUIDED targets refused this many times in a row
    mode_change_timeout_s: float = 5.0   # vehicle s: a mode the companion asked for, not reached ...
    mode_change_timeout_wall_s: float = 2.0  # ... and wall s (the answer is a round trip over the link;
                                             # never less than two of the commander's whole retry cycles)
    min_engage_height: float = 30.0      # m above the field: no engagement on (or near) the ground
    statustext_interval_s: float = 5.0   # the same message at most this often
    status_interval_s: float = 10.0      # vehicle s between status records
