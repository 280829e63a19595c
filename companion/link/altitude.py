"""How a climb or descent is asked of ArduPlane: an altitude target that moves.

ArduPlane 4.5 and older honour 43001's climb rate (param3); 4.6 and 4.7
re-anchor the demanded altitude at the aircraft's *current* altitude plus
rate x 20 ms on every loop, so a non-zero rate leaves TECS almost nothing to
fly (ArduPilot issue #33846: a commanded 3 m/s gives ~0.1 m/s); a fixed
release will honour it again. A rate of 0 is a step on every version: TECS
flies to the target at its own limits. So the companion sends rate 0 with a
target that moves itself: from the aircraft's altitude when a new goal
arrives, toward the goal at the asked rate, `lead_s` ahead (the autopilot
follows a moving target about its height time constant behind), never past
the goal. On every version the aircraft climbs at about the asked rate.
"""
from __future__ import annotations

import math

GOAL_TOLERANCE_M = 0.5        # a goal within this of the previous one is the same goal
RATE_TOLERANCE = 1e-3         # m/s


class AltitudeProfile:
    def __init__(self, lead_s: float):
        if not lead_s >= 0:
            raise ValueError(f"altitude lead must be >= 0 s, got {lead_s!r}")
        self.lead_s = lead_s
        self._goal: float | None = None
        self._rate = 0.0
        self._start = 0.0
        self._t0 = 0.0

    def reset(self) -> None:
        """Targets cleared (a mode change): the next goal starts from the aircraft."""
        self._goal = None

    def target(self, t: float, goal: float, rate: float, altitude: float | None) -> float:
        """The altitude (m) to send at vehicle time `t` for `goal` (m) at
        `rate` (m/s; 0 = at the autopilot's own limits), the aircraft at
        `altitude` (m, None: unknown)."""
        if rate <= 0 or altitude is None or not math.isfinite(altitude):
            self._goal = None
            return goal
        if (self._goal is None or abs(goal - self._goal) > GOAL_TOLERANCE_M
                or abs(rate - self._rate) > RATE_TOLERANCE or t < self._t0):
            self._goal, self._rate, self._start, self._t0 = goal, rate, altitude, t
        travel = rate * (t - self._t0 + self.lead_s)
        if goal >= self._start:
            return min(self._start + travel, goal)
        return max(self._start - travel, goal)
