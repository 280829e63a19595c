"""The companion's loop: an explicit state machine over a link, a clock and
a pilot.

    CONNECTING -> WAITING -> FLYING -> LANDING -> LANDED
                     ^         |  ^       |
                     |         v  |       v
                     +------ STANDBY <----+        FAILSAFE (from any state)

* CONNECTING: no heartbeat from the autopilot yet.
* WAITING: connected; not engaged (engagement: when the vehicle enters
  GUIDED, or at start, when the companion asks for GUIDED itself).
* FLYING: engaged and in GUIDED: a decision at the end of every 20-s
  primitive (vehicle clock), its targets streamed once per vehicle second.
* LANDING: handed over to the autopilot's AUTO landing on a short final;
  a conflict on final makes the companion go around (ArduPlane's own ADS-B
  avoidance does nothing in the landing stage).
* LANDED: stopped on the runway.
* STANDBY: someone else changed the mode (a pilot), or the companion could
  not fly (commands kept being refused, a mode it asked for was not
  reached): it commands nothing and never takes GUIDED back; if it gave up
  while the vehicle was still in GUIDED it asks for LOITER, so the aircraft
  is not left on its last targets (ArduPlane keeps them for ever). It
  re-engages when the vehicle enters GUIDED again.
* FAILSAFE: the autopilot's heartbeat is lost (> 3 s), or its position or
  clock stopped: no commands; the link is reopened, the streams asked for
  again; when it is back the companion picks up from the vehicle's mode:
  still GUIDED (or AUTO), it carries on; held in LOITER while the link was
  down, it asks for GUIDED again (`after_link_loss = "resume"`) or stands
  by (a second failsafe before GUIDED is back is the same link loss); in
  any other mode someone else took over: it stands by.

The loop acts once per vehicle second (the tick) and then heartbeats, so a
lockstep SITL waits for it; without ticks it still heartbeats at 1 Hz of
wall time, once it has heard the autopilot (its first heartbeat then comes
after its stream requests, and a lockstep SITL's first second is the same
whichever process started first). Every change of state, failsafe and decision is emitted as a
record, and failsafes and hand-overs are told to the ground station as
STATUSTEXT (rate-limited).
"""
from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from ..aircraft import ApproachProfile
from ..airport import Airport, Runway
from ..geo import bearing
from ..link.mavlink import ML
from ..types import Agent, AircraftState, GuidedTargets, MissionItem
from .approach import handover_item, landing_mission
from .pilot import ANNOUNCED_EVENTS, PlannerPilot
from .records import decision_record, state_record, targets_record
from .scene import build_scene

log = logging.getLogger(__name__)

# LANDED is stopped: on the ground and slower than this (m/s). At 2 m/s, with the brakes eased
# near the stop, the companion called it landed (and exited) while the aircraft still rolled
STOPPED_MPS = 0.5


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


class Link(Protocol):
    """What the loop needs of the vehicle (companion.link.vehicle.MavlinkVehicle;
    a test may drive the loop with its own)."""
    mode: str | None
    armed: bool
    landed_state: int | None
    home_alt: float | None
    wind_en: tuple[float, float] | None
    mission_state: str | None
    reboots: int                     # times the vehicle's clock went back (the autopilot rebooted)
    traffic: object                  # companion.link.traffic.TrafficTable
    ownship: object                  # companion.link.ownship.Ownship
    commander: object                # companion.link.commander.Commander

    def poll(self, timeout_s: float = 0.0) -> int: ...
    def settle(self, timeout_s: float) -> None: ...
    def heartbeat_age(self) -> float | None: ...
    def take_tick(self) -> float | None: ...
    def wind(self) -> tuple[float, float]: ...
    def heartbeat(self, system_status: int) -> None: ...
    def statustext(self, severity: int, text: str) -> None: ...
    def request_streams(self) -> None: ...
    def send_targets(self, targets: GuidedTargets) -> None: ...
    def set_mode(self, name: str) -> None: ...
    def set_current_item(self, seq: int) -> None: ...

    def set_auto_airspeed(self, eas: float) -> None: ...
    def mission_current(self) -> int | None: ...
    def upload_mission(self, items: list[MissionItem]) -> None: ...
    def reconnect(self) -> None: ...

    def slow_streams(self, t: float) -> dict[str, float]: ...


@dataclass(frozen=True)
class PreviousFlight:
    """A flight a killed companion left unfinished (companion.app.restart)."""
    folder: str
    state: str                           # FLYING | LANDING when it was killed
    runway: str
    t: float                             # its last vehicle second


STREAM_REASK_S = 10.0          # vehicle s between two requests of streams that arrive too slowly
# the runway is chosen from the autopilot's wind estimate at engagement, and ArduPlane's estimate
# converges over the first minutes (a straight flight tells it little): while the aircraft is still
# this far from the field, a runway with this much more headwind is taken instead
RUNWAY_RECHOICE_M = 5000.0
RUNWAY_RECHOICE_HEADWIND = 1.5     # m/s (3 kt)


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


class CompanionLoop:
    def __init__(self, link: Link, clock: Callable[[], float], airport: Airport,
                 start_flight: Callable[[Runway, AircraftState], PlannerPilot],
                 approach: ApproachProfile, config: LoopConfig = LoopConfig(),
                 emit: Callable[[dict], None] = lambda record: None, own_id: str = "OWN",
                 previous: PreviousFlight | None = None):
        self.link = link
        self.clock = clock
        self.airport = airport
        self.start_flight = start_flight
        self.approach = approach
        self.config = config
        self.emit = emit
        self.own_id = own_id
        self.previous = previous                  # a killed companion's flight, decided at engagement
        self._back_in_guided_at: float | None = None  # came back (link, restart) to GUIDED, at this second
        # GUIDED asked for after a link loss and not seen yet: a failsafe meanwhile is the same loss
        self._resuming_after_link_loss = False
        self.state = State.CONNECTING
        self.failsafe: str | None = None          # why, while in FAILSAFE
        self.failsafe_kind: str | None = None     # "link" | "ownship" | "clock"
        self.resume_state: State | None = None    # where FAILSAFE returns to
        self.pilot: PlannerPilot | None = None
        self.runway: Runway | None = None
        self.t: float | None = None               # the latest tick (vehicle s)
        self.last_targets: GuidedTargets | None = None
        # a mode we asked for: its name, since when (vehicle s: the first tick after asking) and wall s
        self.expect_mode: tuple[str, float | None, float] | None = None
        self.handover: dict | None = None         # the handover under way: its stage and start
        self.changes: list[tuple[float | None, str, str, str]] = []
        self.failsafes = 0
        self.decisions = 0
        self.fallbacks = 0
        self.handover_failures = 0
        self.stream_reasks = 0                    # streams asked for again because they slowed down
        self.runway_changes = 0                   # runways given up for a better one as the wind estimate settled
        self._streams_reasked_at = -math.inf
        self.mission_retries = 0                  # landing-mission uploads tried again after a failure
        self.tick_to_targets_ms: list[float] = []   # per decision: vehicle tick in -> its targets out
        self._mode_seen: str | None = None
        self._connected_tick: float | None = None     # the first vehicle second heard since connecting
        self._hb_wall = -math.inf
        self._last_reconnect = clock()
        self._last_stream_request = -math.inf
        self._said: dict[str, float] = {}
        self._events_seen = 0
        self._next_status = 0.0
        self._asked_guided = False
        self._tick_wall = clock()
        self._reboots = 0
        self.done = False

    # -- the loop ------------------------------------------------------------------------
    def step(self, timeout_s: float = 0.02) -> None:
        self.link.poll(timeout_s)
        now = self.clock()
        self._check_link(now)
        tick = self.link.take_tick()
        if tick is not None and self.state is not State.CONNECTING:
            self.t = tick
            self._tick_wall = now
            self._on_tick(tick)
            self.link.settle(self.config.settle_s)
            self._heartbeat(self.clock())
        else:
            self._check_clock(now)
            # silent until the autopilot is heard: the first heartbeat then follows the stream
            # requests, so a lockstep SITL starts its first second with them answered
            if self.state is not State.CONNECTING and now - self._hb_wall >= 1.0:
                self._heartbeat(now)

    def _heartbeat(self, now: float) -> None:
        self.link.heartbeat(HEARTBEAT_STATUS[self.state])
        self._hb_wall = now

    # -- states --------------------------------------------------------------------------
    def _go(self, state: State, why: str) -> None:
        if state is self.state:
            return
        old = self.state
        self.state = state
        self.changes.append((self.t, old.value, state.value, why))
        log.info("%s -> %s: %s", old.value, state.value, why)
        self.emit({"type": "state", "t": self.t, "from": old.value, "to": state.value, "why": why,
                   "mode": self.link.mode})
        if state in (State.STANDBY, State.FAILSAFE, State.LANDED, State.LANDING) or old is State.FAILSAFE:
            sev = ML.MAV_SEVERITY_WARNING if state in (State.STANDBY, State.FAILSAFE) else ML.MAV_SEVERITY_INFO
            self.say(sev, f"SoRTS {state.value}: {why}")
        if state in (State.STANDBY, State.FAILSAFE, State.LANDED, State.LANDING):
            self.link.commander.cancel()        # no more targets (set-up requests carry on)
            self.last_targets = None
        if state is not State.LANDING:
            self.handover = None

    def _stand_by(self, why: str) -> None:
        """The companion gives up flying for now. If the vehicle is still in
        GUIDED it would hold the last targets for ever: hand it to LOITER."""
        self._go(State.STANDBY, why)
        self._resuming_after_link_loss = False
        if self.link.mode == "GUIDED":
            self._ask_mode("LOITER")
            self.say(ML.MAV_SEVERITY_WARNING, "SoRTS: LOITER asked for, standing by")

    def _enter_failsafe(self, kind: str, why: str) -> None:
        if self.state is State.FAILSAFE:
            if kind == "link" and self.failsafe_kind != "link":     # the link outranks the rest
                self.emit({"type": "failsafe", "t": self.t, "what": why, "active": True})
                self.failsafe, self.failsafe_kind = why, kind
            return
        self.resume_state = self.state
        self.failsafe, self.failsafe_kind = why, kind
        self.failsafes += 1
        self.emit({"type": "failsafe", "t": self.t, "what": why, "active": True})
        self._go(State.FAILSAFE, why)

    def _recover(self, why: str) -> None:
        """Leave FAILSAFE for wherever the vehicle's mode says the flight is now."""
        mode, was, kind = self.link.mode, self.resume_state, self.failsafe_kind
        if mode != self._mode_seen:                 # a change made while we could not see it
            self.emit({"type": "mode", "t": self.t, "from": self._mode_seen, "to": mode, "by": "vehicle"})
            self._mode_seen = mode
        self.emit({"type": "failsafe", "t": self.t, "what": self.failsafe, "active": False})
        self.failsafe = self.failsafe_kind = None
        if was is State.FLYING and mode == "GUIDED":
            if kind == "link" and self.config.after_link_loss == "resume":
                self._back_in_guided_at = self.t      # the watchdog may not have tripped yet
            self._resume_flying(f"{why}, still in GUIDED")
        elif was is State.LANDING and mode == "AUTO":
            self._go(State.LANDING, f"{why}, still landing")
        elif (was is State.FLYING and (kind == "link" or self._resuming_after_link_loss)
              and mode in self.config.resume_from and self.config.after_link_loss == "resume"):
            # (a second failsafe before GUIDED came back, the positions not flowing yet, is still the
            # link's: on the firmware's link cut the GUIDED asked for was lost and it stood by)
            self._ask_mode("GUIDED")
            self._resuming_after_link_loss = True
            self._resume_flying(f"{why}; the vehicle held in {mode} meanwhile: GUIDED again")
        elif was in (State.FLYING, State.LANDING):
            self._go(State.STANDBY, f"{why}, the vehicle in {mode}: standing by")
        else:
            self._go(was or State.WAITING, f"{why}, mode {mode}")

    def _check_link(self, now: float) -> None:
        age = self.link.heartbeat_age()
        cfg = self.config
        if age is None or age > cfg.heartbeat_timeout_s:
            if age is not None and self.state not in (State.CONNECTING, State.LANDED):
                self._enter_failsafe("link", f"autopilot heartbeat lost ({age:.1f} s)")
            if (age is None or age > cfg.reconnect_after_s) and now - self._last_reconnect > cfg.reconnect_after_s:
                self._last_reconnect = now
                self.link.reconnect()
            return
        if self.state is State.CONNECTING:
            self._connected_tick = None
            self._request_streams(now)
            self._mode_seen = self.link.mode
            self._go(State.WAITING, f"autopilot heard, mode {self.link.mode}")
        elif self.state is State.FAILSAFE and self.failsafe_kind == "link":
            self._request_streams(now)              # it may have rebooted and forgotten them
            self._recover("link back")

    def _check_clock(self, now: float) -> None:
        """Heartbeats but no vehicle time (positions, SYSTEM_TIME): the streams
        stopped (someone reset them, the autopilot rebooted): ask again."""
        if self.state in (State.CONNECTING, State.LANDED) or now - self._tick_wall <= self.config.heartbeat_timeout_s:
            return
        if self.link.heartbeat_age() is None or self.link.heartbeat_age() > self.config.heartbeat_timeout_s:
            return
        if now - self._last_stream_request > self.config.reconnect_after_s:
            self._request_streams(now)
        if self.state in (State.FLYING, State.LANDING):
            self._enter_failsafe("clock", f"no position or time from the vehicle for {now - self._tick_wall:.0f} s")

    def _check_stream_rates(self, t: float) -> None:
        """A ground station sharing the port resets the rates (REQUEST_DATA_STREAM
        overrides SET_MESSAGE_INTERVAL in ArduPilot): ask again, at most every
        10 vehicle seconds, and say so."""
        slow = self.link.slow_streams(t)
        if not slow or t - self._streams_reasked_at < STREAM_REASK_S:
            return
        self._streams_reasked_at = t
        self.stream_reasks += 1
        what = ", ".join(f"{name} at {hz:.1f} Hz" for name, hz in slow.items())
        self.emit({"type": "event", "t": t, "what": f"streams slowed ({what}; someone reset the rates?): "
                                                    "asked for again"})
        self._request_streams(self.clock())

    def _request_streams(self, now: float) -> None:
        self._last_stream_request = now
        self.link.request_streams()

    def _resume_flying(self, why: str) -> None:
        if self.pilot is not None:
            self.pilot.resume(self.t if self.t is not None else 0.0)
            self._pilot_events()
        self.link.commander.reset_refusals()
        self._go(State.FLYING, why)

    def _answer_wall_s(self) -> float:
        """Wall seconds to wait for a mode or the landing item: at least two
        whole retry cycles of the commander, so a lossy link gets every try
        and one more request before the companion gives up."""
        c = self.link.commander
        return max(self.config.mode_change_timeout_wall_s, 2.0 * c.ack_timeout_s * (c.retries + 1))

    def _ask_mode(self, name: str) -> None:
        self.link.set_mode(name)
        # timed from the next tick: self.t may be from before a link loss, and the answer
        # is a round trip over the link, so wall time must pass too (a SITL may run fast)
        self.expect_mode = (name, None, self.clock())

    # -- a vehicle second -------------------------------------------------------------------
    def _on_tick(self, t: float) -> None:
        if self.link.reboots != self._reboots:       # the vehicle's clock started again
            self._reboots = self.link.reboots
            self._next_status = 0.0
            if self.pilot is not None:
                self.pilot.resume(t)
                self._pilot_events()
        self.link.traffic.expire(t)
        self._check_stream_rates(t)
        mode = self.link.mode
        if mode != self._mode_seen:
            old, self._mode_seen = self._mode_seen, mode
            self._mode_changed(old, mode)
        if self.expect_mode is not None:
            name, since, wall = self.expect_mode
            if since is None:
                since = t
                self.expect_mode = (name, t, wall)
            if mode == name:
                self.expect_mode = None
            elif (t - since > self.config.mode_change_timeout_s
                  and self.clock() - wall > self._answer_wall_s()):
                self.expect_mode = None
                self._mode_not_reached(name, mode, t)
            elif (t > since and self.state in (State.FLYING, State.LANDING)
                  and ML.MAV_CMD_DO_SET_MODE not in self.link.commander.pending):
                # every try lost on a bad link: ask again while waiting (a pilot's change of mode
                # meanwhile has already put us in STANDBY, so this never fights one)
                self.link.set_mode(name)
        if self.state is State.WAITING:
            self._maybe_engage(t)
        if self.state is State.FAILSAFE and self.failsafe_kind in ("ownship", "clock"):
            if self._ownship(t) is not None:
                self._recover("position fresh again")
        if self.state is State.FLYING:
            self._fly(t)
        elif self.state is State.LANDING:
            self._land(t)
        if t >= self._next_status:
            self._next_status = t + self.config.status_interval_s
            self.emit(dict(type="status", **self.status()))

    def _mode_not_reached(self, name: str, mode: str | None, t: float) -> None:
        if name == "AUTO" and self.state is State.LANDING and mode == "GUIDED":
            self._go_around(t, f"the vehicle did not enter AUTO (still {mode})")
        elif self.state in (State.FLYING, State.LANDING):
            self._stand_by(f"the vehicle did not enter {name} (still {mode})")

    def _mode_changed(self, old: str | None, new: str | None) -> None:
        if new == "GUIDED":
            self._resuming_after_link_loss = False
        ours = self.expect_mode is not None and self.expect_mode[0] == new
        self.emit({"type": "mode", "t": self.t, "from": old, "to": new, "by": "companion" if ours else "vehicle"})
        if ours:
            return
        back, self._back_in_guided_at = self._back_in_guided_at, None
        if (back is not None and self.state is State.FLYING and new in self.config.resume_from
                and self.t is not None and self.t - back <= self.config.watchdog_grace_s):
            # the vehicle's companion-loss watchdog, tripped by the silence (a lost link, a killed
            # process) just as the companion came back: the hold it was meant to be, so GUIDED again
            self.emit({"type": "event", "t": self.t, "what": f"{new} just after coming back: the vehicle's "
                                                               "companion-loss watchdog; GUIDED again"})
            self._ask_mode("GUIDED")
            return
        if self.state in (State.FLYING, State.LANDING):
            self._go(State.STANDBY, f"mode changed {old} -> {new}, not by the companion")
        elif self.state is State.FAILSAFE and self.resume_state in (State.FLYING, State.LANDING):
            self.resume_state = State.STANDBY        # someone took over meanwhile: do not resume
        elif self.state is State.STANDBY and new == "GUIDED":
            if self.pilot is not None:
                self.pilot.new_pattern(self.t)
            self._resume_flying("re-engaged: the vehicle entered GUIDED")

    def _maybe_engage(self, t: float) -> None:
        own = self._ownship(t)
        if own is None or not self.link.armed or self.link.landed_state == ML.MAV_LANDED_STATE_ON_GROUND:
            return
        if own.alt - self.airport.field_elevation < self.config.min_engage_height:
            return                                   # on the runway, or just lifting off
        if self._connected_tick is None:
            self._connected_tick = t
        # on the vehicle's clock: a lockstep SITL then engages at the same second whatever the load
        if self.link.wind_en is None and t - self._connected_tick < self.config.wind_wait_s:
            return
        if self.previous is not None:
            previous, self.previous = self.previous, None
            if self._pick_up(previous, t, own):
                return
        if self.link.mode == "GUIDED":
            self._go(State.FLYING, "engaged: the vehicle is in GUIDED")
        elif self.config.engage == "at_start" and not self._asked_guided:
            self._asked_guided = True
            self._ask_mode("GUIDED")
            self._go(State.FLYING, "engaged at start: GUIDED asked for")

    def _pick_up(self, previous: PreviousFlight, t: float, own: AircraftState) -> bool:
        """Started again after a crash: the flight the killed process left is
        this one if the vehicle's clock carried on from its last second.
        Resume it (the same runway; GUIDED asked for again if the vehicle's
        companion-loss watchdog holds it in LOITER; the AUTO landing watched
        again) or stand by, as configured. False: not that flight."""
        cfg, mode = self.config, self.link.mode
        record = {"type": "restart", "t": t, "previous": previous.folder, "previous_state": previous.state,
                  "previous_t": previous.t, "runway": previous.runway, "mode": mode}
        if not previous.t <= t <= previous.t + cfg.restart_window_s:
            self.emit(dict(record, action="none: another flight (the vehicle clock did not carry on)"))
            return False
        if cfg.after_restart == "standby":
            self.emit(dict(record, action="standby"))
            self._stand_by(f"restarted mid-flight (after_restart = standby), mode {mode}")
            return True
        try:
            self.runway = self.airport.runway(previous.runway)
        except KeyError:
            self.emit(dict(record, action="none: runway not at this airport"))
            return False
        if previous.state == "LANDING" and mode == "AUTO":
            self.emit(dict(record, action="resume landing"))
            self._start(t, own, upload=False)      # the mission is on the vehicle, flying it
            self.pilot.watching_landing()
            self._go(State.LANDING, f"restarted on the AUTO landing, runway {self.runway.ident}: watching it")
        elif mode == "GUIDED" or mode in cfg.resume_from:
            self.emit(dict(record, action="resume"))
            if mode != "GUIDED":
                self._ask_mode("GUIDED")
            else:                                  # its watchdog may not have tripped yet
                self._back_in_guided_at = t
            self._go(State.FLYING, f"restarted mid-flight, the vehicle in {mode}: resuming, "
                                   f"runway {self.runway.ident}")
        else:
            self.emit(dict(record, action="standby: the mode is someone else's"))
            self._go(State.STANDBY, f"restarted mid-flight, the vehicle in {mode}: standing by")
        return True

    def _ownship(self, t: float) -> AircraftState | None:
        age = self.link.ownship.age(t)
        if age is None or age > self.config.ownship_stale_s:
            return None
        return self.link.ownship.state(t, self.link.wind(), self.config.ownship_stale_s)

    def _fly(self, t: float) -> None:
        if self.link.mode != "GUIDED":
            return              # GUIDED asked for and not reached yet: command nothing
        own = self._ownship(t)
        if own is None:
            self._enter_failsafe("ownship", "ownship position stale")
            return
        if self.pilot is None:
            self._start(t, own)
        elif self._runway_rechosen(t, own):
            return
        used = []

        def scene():
            used.append(self._scene(t, own))
            return used[-1]
        # the sequence is kept with every aircraft heard, not only the planner's nearest
        step = self.pilot.step(t, own, scene, lambda: self.link.traffic.agents(
            t, own.position, self.link.wind(), self.runway.ident, nearest=None))
        self._pilot_events()
        if step.hand_over:
            self._hand_over(t, own)
            return
        if self.link.mission_state == "failed":
            # lost on a bad link: again now, not on the short final where it is needed
            self.mission_retries += 1
            self.emit({"type": "event", "t": t, "what": "landing mission upload failed: uploading it again"})
            self.link.upload_mission(landing_mission(self.airport, self.runway, self.approach))
        targets = step.targets or self.last_targets
        if targets is not None:
            self.link.send_targets(targets)
            self.last_targets = targets
        if step.decision is not None:         # with the time from the vehicle's tick to its targets sent
            self._record_decision(step.decision, used[-1], t, (self.clock() - self._tick_wall) * 1000.0)
        c = self.link.commander
        if c.refusals_in_a_row >= self.config.refusals_to_standby:
            self._stand_by(f"targets refused {c.refusals_in_a_row} times ({c.last_refusal})")

    def _start(self, t: float, own: AircraftState, upload: bool = True) -> None:
        wind = self.link.wind()
        if self.runway is None:          # (a restarted flight keeps the runway it flew to)
            self.runway = (self.airport.runway(self.config.runway) if self.config.runway
                           else self.airport.active_runway(wind))
        self.pilot = self.start_flight(self.runway, own)
        if upload:
            self.link.upload_mission(landing_mission(self.airport, self.runway, self.approach))
        rules = self.pilot.planner.ctx.rules_of(self.own_id)
        self.emit({"type": "reference", "t": t, "runway": self.runway.ident, "start": state_record(own),
                   "wind_en": [round(w, 3) for w in wind], "base_extension_m": rules.base_extension})
        self.say(ML.MAV_SEVERITY_INFO, f"SoRTS flying: runway {self.runway.ident}")

    def _runway_rechosen(self, t: float, own: AircraftState) -> bool:
        """Far out, the wind estimate now favours another runway clearly: fly
        to that one instead (a new pattern, a new landing mission)."""
        if self.config.runway or math.hypot(own.east, own.north) < RUNWAY_RECHOICE_M:
            return False
        wind = self.link.wind()
        best = self.airport.active_runway(wind)
        if best.ident == self.runway.ident or best.headwind(wind) - self.runway.headwind(wind) < RUNWAY_RECHOICE_HEADWIND:
            return False
        old = self.runway.ident
        self.runway = best
        self.runway_changes += 1
        speed, frm = math.hypot(*wind), math.degrees(bearing(*wind, 0.0, 0.0))      # where it blows from
        why = f"runway {best.ident} instead of {old}: the wind estimate is now {frm:.0f} deg at {speed:.1f} m/s"
        self.emit({"type": "event", "t": t, "what": why})
        self.say(ML.MAV_SEVERITY_NOTICE, f"SoRTS: {why}")
        self._start(t, own)
        return True

    def _scene(self, t: float, own: AircraftState):
        wind = self.link.wind()
        ego = Agent(self.own_id, own, self.runway.ident, self.link.ownship.track(t, own))
        others = self.link.traffic.agents(t, own.position, wind, self.runway.ident)
        return build_scene(t, ego, others, wind)

    def _record_decision(self, d, scene, t: float, tick_to_targets_ms: float | None = None) -> None:
        self.decisions += 1
        if d.info.get("fallback"):
            self.fallbacks += 1
        rec = decision_record(d, scene, self.pilot.executor.primitives)
        rec["targets"] = targets_record(self.pilot.executor.targets(t))
        rec["tick_to_targets_ms"] = None if tick_to_targets_ms is None else round(tick_to_targets_ms, 2)
        if tick_to_targets_ms is not None:
            self.tick_to_targets_ms.append(tick_to_targets_ms)
        self.emit(rec)

    def _pilot_events(self) -> None:
        events = self.pilot.events
        for when, what in events[self._events_seen:]:
            self.emit({"type": "event", "t": when, "what": what})
            if what.startswith(ANNOUNCED_EVENTS):
                self.say(ML.MAV_SEVERITY_WARNING, f"SoRTS: {what}")
        self._events_seen = len(events)

    # -- the landing ----------------------------------------------------------------------
    def _hand_over(self, t: float, own: AircraftState) -> None:
        """Short final: the first final fix ahead made current (and confirmed:
        AUTO from any other item would fly back out), then AUTO; in AUTO,
        the item is checked again (MIS_RESTART = 1 starts the mission over)."""
        state = self.link.mission_state
        if state != "done":
            if state in (None, "failed"):
                self.link.upload_mission(landing_mission(self.airport, self.runway, self.approach))
            self.pilot.cancel_handover()        # ask again next second, once the mission is there
            if self.last_targets is not None:
                self.link.send_targets(self.last_targets)
            return
        self._go(State.LANDING, f"short final, runway {self.runway.ident}: AUTO landing")
        item = handover_item(self.runway, own)
        self.handover = {"stage": "current", "since": t, "wall": self.clock(), "item": item}
        self.link.set_current_item(item)

    def _advance_handover(self, t: float) -> None:
        h, c = self.handover, self.link.commander
        if h is None:
            return
        if h["stage"] == "auto":
            self._check_auto_item(t)
            return
        if h["stage"] != "current":
            return
        item = h["item"]
        ack = c.acks.get(ML.MAV_CMD_DO_SET_MISSION_CURRENT)
        answered = ack is not None and ack[1] >= h["wall"]
        if self.link.mission_current() == item or (answered and ack[0] == ML.MAV_RESULT_ACCEPTED):
            h["stage"] = "auto"
            self._ask_mode("AUTO")
        elif answered and ack[0] != ML.MAV_RESULT_ACCEPTED:
            self._go_around(t, "the vehicle refused to make the landing item current")
        elif (t - h["since"] > self.config.mode_change_timeout_s
              and self.clock() - h["wall"] > self._answer_wall_s()):
            self._go_around(t, "the landing item could not be made current")
        else:
            if ML.MAV_CMD_DO_SET_MISSION_CURRENT not in c.pending:
                self.link.set_current_item(item)  # its retries all lost: ask again while there is time
            if self.last_targets is not None:
                self.link.send_targets(self.last_targets)     # still GUIDED: keep flying the final

    def _check_auto_item(self, t: float) -> None:
        """In AUTO, the mission where the handover put it: with MIS_RESTART = 1
        ArduPlane starts the mission over at item 1 on entering AUTO (the
        fix 3 km out, behind the aircraft); made current again in AUTO, it
        flies it at once."""
        h = self.handover
        current = self.link.mode == "AUTO" and self.link.mission_current()
        if current is None or current is False:
            return
        if not h.get("speed"):
            # the fixes at the approach speed (AUTO flies waypoints at AIRSPEED_CRUISE, and entering
            # AUTO reset any earlier DO_CHANGE_SPEED); the landing's own approach stage then takes over
            h["speed"] = True
            self.link.set_auto_airspeed(self.approach.approach_speed)
        if current >= h["item"]:
            h["stage"] = "landing"
            return
        if ML.MAV_CMD_DO_SET_MISSION_CURRENT not in self.link.commander.pending:
            if not h.get("restarted"):
                h["restarted"] = True
                self.emit({"type": "event", "t": t, "what": f"AUTO started at item {current}, not {h['item']} "
                                                            "(MIS_RESTART = 1?): made current again"})
            self.link.set_current_item(h["item"])

    @property
    def go_arounds(self) -> int:
        """Every kind (the gate, a missed approach, off the AUTO landing): the pilot's count."""
        return self.pilot.go_arounds if self.pilot is not None else 0

    def _go_around(self, t: float, why: str) -> None:
        """A handover that did not happen: the climb-out on the runway heading,
        then a new pattern; one that fails twice stands by instead."""
        self.handover_failures += 1
        if self.handover_failures >= 2:
            self._stand_by(f"handover failed twice ({why})")
            return
        self.pilot.go_around(t, why)
        self._pilot_events()
        self._leave_landing(t, why)

    def _leave_landing(self, t: float, why: str) -> None:
        """Back to GUIDED (if not there) and flying: the pilot climbs out."""
        if self.link.mode != "GUIDED":
            self._ask_mode("GUIDED")
        self.link.commander.reset_refusals()
        self._go(State.FLYING, f"go around: {why}")

    def _land(self, t: float) -> None:
        self._advance_handover(t)
        if self.state is not State.LANDING:
            return
        own = self._ownship(t)
        if own is None:
            return
        landed = self.link.landed_state == ML.MAV_LANDED_STATE_ON_GROUND or not self.link.armed
        if landed and math.hypot(self.link.ownship.fix.ve, self.link.ownship.fix.vn) < STOPPED_MPS:
            self._go(State.LANDED, f"stopped on runway {self.runway.ident}")
            self.done = True
            return
        if self.link.mode != "AUTO" or landed:
            return
        wind = self.link.wind()
        # the pilot watches the final against every aircraft heard, not only the planner's nearest
        step = self.pilot.step(t, own, lambda: self._scene(t, own),
                               lambda: self.link.traffic.agents(t, own.position, wind, self.runway.ident,
                                                                nearest=None), wind)
        if step.go_around:
            self._pilot_events()
            self._leave_landing(t, step.go_around)

    # -- telling --------------------------------------------------------------------------
    def say(self, severity: int, text: str) -> None:
        """A STATUSTEXT to the ground station, the same one at most every few seconds."""
        now = self.clock()
        if now - self._said.get(text, -math.inf) < self.config.statustext_interval_s:
            return
        self._said[text] = now
        self.link.statustext(severity, text)

    def status(self) -> dict:
        link, t = self.link, self.t
        nearest = None
        fix = link.ownship.fix
        if fix is not None and t is not None:
            near = link.traffic.nearest(t, np.array([fix.east, fix.north, fix.alt]), 1)
            if near:
                tr, d = near[0]
                nearest = {"id": tr.callsign or tr.id, "distance_m": round(d, 0),
                           "vertical_m": round(float(tr.predict(t)[2] - fix.alt), 0)}
        ack = link.commander.last_ack
        refused = {k: n for k, n in link.traffic.counts.items() if k not in ("new", "accepted", "repeat")}
        bad = {k: n for k, n in getattr(link, "stats", {}).items()
               if k in ("bad_frames", "unknown_messages", "bad_values")}
        return {"t": t, "state": self.state.value, "mode": link.mode, "failsafe": self.failsafe,
                "traffic_refused": refused, "link_bad": bad,
                "next_decision_s": (round(self.pilot.seconds_to_decision(t), 1)
                                    if self.pilot is not None and t is not None and self.state is State.FLYING
                                    else None),
                "nearest": nearest, "last_ack": None if ack is None else f"{ack[0]} {ack[1]}",
                "decisions": self.decisions, "tracks": len(link.traffic.tracks)}
