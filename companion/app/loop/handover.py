"""The landing: on the short final the mission's landing item made current
(and checked again in AUTO), then AUTO; the final watched, a go-around
when the handover fails or the runway is not free; LANDED when stopped."""
from __future__ import annotations

import math

from ...autonomy.approach import handover_item, landing_mission
from ...link.mavlink import ML
from ...types import AircraftState
from .states import STOPPED_MPS, State


class Handover:
    """The loop's landing (a part of CompanionLoop, over its state)."""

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
