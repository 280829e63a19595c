"""The state machine and the flying: engagement, the decisions every 20 s
and their targets once a vehicle second, modes asked for and watched,
standing by. The failsafes, the landing, the restart pick-up and the
telling are its other rooms (failsafe.py, handover.py, pickup.py, status.py)."""
from __future__ import annotations

import logging
import math
from typing import Callable

from ...aircraft import ApproachProfile
from ...airspace.airport import Airport, Runway
from ...autonomy.approach import landing_mission
from ...autonomy.pilot import ANNOUNCED_EVENTS, PlannerPilot
from ...autonomy.records import decision_record, state_record, targets_record
from ...autonomy.scene import build_scene
from ...geo import bearing
from ...link.mavlink import ML
from ...types import Agent, AircraftState, GuidedTargets
from .failsafe import Failsafes
from .handover import Handover
from .link import Link
from .pickup import PickUp
from .states import HEARTBEAT_STATUS, RUNWAY_RECHOICE_HEADWIND, RUNWAY_RECHOICE_M, LoopConfig, PreviousFlight, State
from .status import Status

log = logging.getLogger(__name__)


class CompanionLoop(Failsafes, Handover, PickUp, Status):
    def __init__(self, link: Link, clock: Callable[[], float], airport: Airport,
                 start_flight: Callable[[Runway, AircraftState], PlannerPilot],
                 approach: ApproachProfile, config: LoopConfig = LoopConfig(),
                 emit: Callable[[dict], None] = lambda record: None, own_id: str = "OWN",
                 previous: PreviousFlight | None = None, runway_needed: float = 0.0):
        self.link = link
        self.clock = clock
        self.airport = airport
        self.start_flight = start_flight
        self.approach = approach
        self.config = config
        self.emit = emit
        self.own_id = own_id
        self.previous = previous                  # a killed companion's flight, decided at engagement
        self.runway_needed = runway_needed        # m: runways shorter are not chosen (the type's landing)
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
                           else self.airport.active_runway(wind, self.runway_needed))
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
        best = self.airport.active_runway(wind, self.runway_needed)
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

    @property
    def go_arounds(self) -> int:
        """Every kind (the gate, a missed approach, off the AUTO landing): the pilot's count."""
        return self.pilot.go_arounds if self.pilot is not None else 0
