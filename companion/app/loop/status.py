"""What the loop tells: STATUSTEXT to the ground station (rate-limited)
and the status record every few vehicle seconds."""
from __future__ import annotations

import math

import numpy as np

from .states import State


class Status:
    """The loop's telling (a part of CompanionLoop, over its state)."""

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
