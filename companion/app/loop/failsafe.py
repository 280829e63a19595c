"""The link and clock failsafes: the autopilot's heartbeat lost, its
positions or clock stopped, the streams slowed by someone else; and where
the flight goes when they come back (the vehicle's mode decides)."""
from __future__ import annotations

from .states import STREAM_REASK_S, State


class Failsafes:
    """The loop's failsafes (a part of CompanionLoop, over its state)."""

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
