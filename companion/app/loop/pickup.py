"""A killed companion's flight picked up by the next one: the same flight
if the vehicle's clock carried on from its last second (companion.app.restart
finds it in the logs)."""
from __future__ import annotations

from ...types import AircraftState
from .states import PreviousFlight, State


class PickUp:
    """The loop's restart pick-up (a part of CompanionLoop, over its state)."""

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
