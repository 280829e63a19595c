"""Commands to the autopilot, each answered: ArduPlane's GUIDED targets,
mode changes, the current mission item, and the landing mission's upload.

Every command is matched to its COMMAND_ACK by command number (MAVLink's
ACK carries no sequence number, so one command of a kind is outstanding
at a time; a newer one supersedes it), retried after `ack_timeout_s`, and
its result counted. GUIDED targets go out as COMMAND_INT with the frame
stated: 43000 airspeed (frame GLOBAL, unused), 43001 altitude above home
(GLOBAL_RELATIVE_ALT, what every ArduPlane since 4.1 accepts), 43002
heading (GLOBAL, unused), as ArduPlane's GCS_MAVLink handles them.
"""
from __future__ import annotations

import logging
import math
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Callable

from ..types import GuidedTargets, MissionItem
from ..units import G, tas_to_eas
from .altitude import AltitudeProfile
from .mavlink import ML

log = logging.getLogger(__name__)

GUIDED_COMMANDS = (ML.MAV_CMD_GUIDED_CHANGE_SPEED, ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE,
                   ML.MAV_CMD_GUIDED_CHANGE_HEADING)
REFUSED = (ML.MAV_RESULT_DENIED, ML.MAV_RESULT_FAILED, ML.MAV_RESULT_UNSUPPORTED)


def command_name(command: int) -> str:
    entry = ML.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry else str(command)


def result_name(result: int) -> str:
    entry = ML.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry else str(result)


@dataclass
class _Pending:
    command: int
    send: Callable[[], None]
    first_sent: float
    last_sent: float
    attempts: int = 1


@dataclass
class AutopilotLimits:
    """The autopilot's own limits, read from its parameters at connection
    (defaults until then): targets are kept inside them, so none is refused
    for a rounding of float32 at the edge."""
    airspeed_min: float = 0.0          # m/s (AIRSPEED_MIN)
    airspeed_max: float = math.inf     # (AIRSPEED_MAX)
    roll_limit: float = math.radians(30)   # rad (ROLL_LIMIT_DEG): what "no turn limit" means


@dataclass
class CommandStats:
    sent: Counter = field(default_factory=Counter)       # command name -> transmissions
    results: Counter = field(default_factory=Counter)    # (command name, result name) -> count
    timeouts: Counter = field(default_factory=Counter)   # command name -> given up after retries
    superseded: int = 0

    def as_dict(self) -> dict:
        return {"sent": dict(self.sent), "results": {f"{c} {r}": n for (c, r), n in self.results.items()},
                "timeouts": dict(self.timeouts), "superseded": self.superseded}


class Commander:
    """Sends commands over `mav` (a pymavlink MAVLink object) to one
    autopilot; `clock` is wall time (ACK timeouts are about the link)."""

    def __init__(self, mav, target_system: int, target_component: int, clock: Callable[[], float],
                 ack_timeout_s: float = 1.0, retries: int = 2, altitude_lead_s: float = 6.0):
        self.mav = mav
        self.target = (target_system, target_component)
        self.clock = clock
        self.ack_timeout_s = ack_timeout_s
        self.retries = retries
        self.limits = AutopilotLimits()
        self.stats = CommandStats()
        self.pending: dict[int, _Pending] = {}
        self.last_ack: tuple[str, str, float] | None = None
        self.acks: dict[int, tuple[int, float]] = {}     # command -> (latest result, wall time)
        self.refused: dict[int, int] = {}   # GUIDED target command -> refusals since it was last accepted
        self.last_refusal: str | None = None
        self.queue: deque[tuple[int, tuple]] = deque()   # set-up commands, one at a time
        self.altitude = AltitudeProfile(altitude_lead_s)

    # -- sending ------------------------------------------------------------------------
    def _issue(self, command: int, send: Callable[[], None]) -> None:
        now = self.clock()
        if command in self.pending:
            self.stats.superseded += 1
        send()
        self.stats.sent[command_name(command)] += 1
        self.pending[command] = _Pending(command, send, now, now)

    def command_int(self, command: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0,
                    x: int = 0, y: int = 0, z: float = 0.0) -> None:
        ts, tc = self.target
        self._issue(command, lambda: self.mav.command_int_send(ts, tc, frame, command, 0, 0, p1, p2, p3,
                                                               p4, x, y, z))

    def command_long(self, command: int, *params: float) -> None:
        ts, tc = self.target
        p = list(params) + [0.0] * (7 - len(params))
        # the confirmation field counts retransmissions, as the protocol asks
        state = {"confirmation": 0}

        def send():
            self.mav.command_long_send(ts, tc, command, state["confirmation"], *p)
            state["confirmation"] = min(state["confirmation"] + 1, 255)
        self._issue(command, send)

    def queue_long(self, command: int, *params: float) -> None:
        """A set-up command (stream rates, requests) sent when the previous one
        of the same number has been answered: their ACKs cannot be told apart."""
        self.queue.append((command, params))
        self._send_queued()

    def _send_queued(self) -> None:
        while self.queue and self.queue[0][0] not in self.pending:
            command, params = self.queue.popleft()
            self.command_long(command, *params)
            if self.queue and self.queue[0][0] == command:
                break

    def send_targets(self, targets: GuidedTargets, home_alt: float, altitude: float | None = None,
                     t: float = 0.0) -> None:
        """The three GUIDED targets (ArduPlane 43000-43002) at vehicle time
        `t`. The airspeed is true; ArduPlane holds equivalent airspeed, so it
        goes out as EAS at `altitude` (m MSL, the aircraft's now). The climb
        goes out as a moving altitude with rate 0 (companion.link.altitude)."""
        lim = self.limits
        eas = tas_to_eas(targets.airspeed, altitude) if altitude is not None else targets.airspeed
        airspeed = min(max(eas, lim.airspeed_min + 0.01), lim.airspeed_max - 0.01)
        self.command_int(ML.MAV_CMD_GUIDED_CHANGE_SPEED, ML.MAV_FRAME_GLOBAL,
                         ML.SPEED_TYPE_AIRSPEED, airspeed, 0.0)
        z = self.altitude.target(t, targets.altitude, targets.climb_rate, altitude) - home_alt
        if abs(z) < 0.01:                 # ArduPlane DENIES a relative altitude of exactly 0
            z = 0.01
        self.command_int(ML.MAV_CMD_GUIDED_CHANGE_ALTITUDE, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                         0.0, 0.0, 0.0, z=z)
        heading = math.degrees(targets.heading) % 360.0
        if heading >= 359.995:            # float32 must not round it up to 360 (DENIED)
            heading = 0.0
        # no turn limit (a straight primitive) means the aircraft's roll limit,
        # as it does for an in-process autopilot; ArduPlane would read 0 as 0.05 m/s/s
        accel = targets.lateral_accel if targets.lateral_accel > 0 else G * math.tan(lim.roll_limit)
        self.command_int(ML.MAV_CMD_GUIDED_CHANGE_HEADING, ML.MAV_FRAME_GLOBAL,
                         ML.HEADING_TYPE_HEADING, heading, accel)

    def set_mode(self, custom_mode: int) -> None:
        self.command_long(ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode)

    def set_current_item(self, seq: int) -> None:
        self.command_long(ML.MAV_CMD_DO_SET_MISSION_CURRENT, seq)

    def set_auto_airspeed(self, eas: float) -> None:
        """DO_CHANGE_SPEED in AUTO: the mission's legs at this indicated
        (equivalent) airspeed, as an aircraft file's approach speed is given,
        until the next mode change (which resets it)."""
        eas = min(max(eas, self.limits.airspeed_min + 0.01), self.limits.airspeed_max - 0.01)
        self.command_long(ML.MAV_CMD_DO_CHANGE_SPEED, ML.SPEED_TYPE_AIRSPEED, eas, -1.0)

    def cancel(self) -> None:
        """Stop retrying GUIDED targets (the link is gone, the companion stands
        by, or it handed over); set-up requests and mode changes carry on."""
        for command in GUIDED_COMMANDS:
            self.pending.pop(command, None)
        self.altitude.reset()

    @property
    def refusals_in_a_row(self) -> int:
        """The most refusals in a row of any one GUIDED target command (one
        always refused, an airspeed out of range say, counts even while the
        other two are accepted)."""
        return max(self.refused.values(), default=0)

    def reset_refusals(self) -> None:
        self.refused.clear()

    # -- answers ------------------------------------------------------------------------
    def on_ack(self, command: int, result: int) -> None:
        if result == ML.MAV_RESULT_IN_PROGRESS:
            return
        name, res = command_name(command), result_name(result)
        self.stats.results[(name, res)] += 1
        self.last_ack = (name, res, self.clock())
        self.acks[command] = (result, self.clock())
        answered = self.pending.pop(command, None) is not None
        self._send_queued()
        if command in GUIDED_COMMANDS and answered:      # a second answer to one command counts once
            if result in REFUSED:
                self.refused[command] = self.refused.get(command, 0) + 1
                self.last_refusal = f"{name} {res}"
            elif result == ML.MAV_RESULT_ACCEPTED:
                self.refused[command] = 0

    def poll(self) -> None:
        """Retry what has waited too long for its ACK; give up after `retries`."""
        now = self.clock()
        for command, p in list(self.pending.items()):
            if now - p.last_sent < self.ack_timeout_s:
                continue
            if p.attempts > self.retries:
                del self.pending[command]
                self.stats.timeouts[command_name(command)] += 1
                log.warning("no COMMAND_ACK for %s after %d attempts", command_name(command), p.attempts)
                continue
            p.send()
            p.attempts += 1
            p.last_sent = now
            self.stats.sent[command_name(command)] += 1
        self._send_queued()

    def result_of(self, command: int) -> tuple[str, str, float] | None:
        return self.last_ack if self.last_ack and self.last_ack[0] == command_name(command) else None


MISSION_TIMEOUT_S = 1.5     # the mission upload's own patience, whatever the commands' ack timeout
MISSION_RETRIES = 4


class MissionUpload:
    """The mission protocol's upload: MISSION_COUNT, the vehicle asks for each
    item (MISSION_REQUEST or _INT), then MISSION_ACK. Resent when the vehicle
    is silent for `timeout_s`, abandoned after `retries`.

    Item altitudes (MSL in MissionItem) go out above `home_alt` in
    GLOBAL_RELATIVE_ALT_INT: ArduPlane flares at LAND_FLARE_ALT above the
    landing point as its own altitude has it, and an absolute landing
    altitude would move the flare by the error of the GPS altitude home was
    set with (home itself, item 0, stays absolute). Without a home yet,
    absolute."""

    def __init__(self, mav, target_system: int, target_component: int, items: list[MissionItem],
                 clock: Callable[[], float], timeout_s: float = MISSION_TIMEOUT_S,
                 retries: int = MISSION_RETRIES, home_alt: float | None = None):
        self.mav = mav
        self.home_alt = home_alt
        self.out_of_sequence = 0
        self.target = (target_system, target_component)
        self.items = items
        self.clock = clock
        self.timeout_s = timeout_s
        self.retries = retries
        self.state = "uploading"            # uploading | done | failed
        self.error: str | None = None
        self._last = clock()
        self._tries = 1
        self._send_count()

    def _send_count(self) -> None:
        self.mav.mission_count_send(*self.target, len(self.items), ML.MAV_MISSION_TYPE_MISSION)

    def on_request(self, seq: int) -> None:
        if self.state != "uploading":
            return
        if not 0 <= seq < len(self.items):
            self._fail(f"the vehicle asked for item {seq} of {len(self.items)}")
            return
        it = self.items[seq]
        p = tuple(it.params) + (0.0,) * (4 - len(it.params))
        if seq == 0 or self.home_alt is None:
            frame, alt = ML.MAV_FRAME_GLOBAL_INT, float(it.alt)
        else:
            frame, alt = ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, float(it.alt) - self.home_alt
        self.mav.mission_item_int_send(*self.target, it.seq, frame, it.command,
                                       0, 1, *p[:4], int(round(it.lat * 1e7)), int(round(it.lon * 1e7)),
                                       alt, ML.MAV_MISSION_TYPE_MISSION)
        self._last, self._tries = self.clock(), 1

    def on_ack(self, result: int) -> None:
        if self.state != "uploading":
            return
        if result == ML.MAV_MISSION_ACCEPTED:
            self.state = "done"
        elif result == ML.MAV_MISSION_INVALID_SEQUENCE:
            # ArduPilot's answer to an item that came twice (a slow link's retry): the transfer
            # stays open and it asks again for the one it needs; not a refusal
            self.out_of_sequence += 1
        else:
            entry = ML.enums["MAV_MISSION_RESULT"].get(result)
            self._fail(f"the vehicle refused the mission: {entry.name if entry else result}")

    def poll(self) -> None:
        if self.state != "uploading" or self.clock() - self._last < self.timeout_s:
            return
        if self._tries > self.retries:
            self._fail(f"no answer to the mission upload after {self._tries} tries")
            return
        self._tries += 1
        self._last = self.clock()
        self._send_count()

    def _fail(self, why: str) -> None:
        self.state, self.error = "failed", why
        log.warning("mission upload failed: %s", why)
