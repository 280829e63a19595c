"""Who gives way when two aircraft meet: the right-of-way rules of
14 CFR 91.113, used to judge an encounter after the fact (which aircraft
of a loss of separation was the one to keep clear).

In order: an aircraft on final approach has the right-of-way over the
others (g); of two approaching to land, the lower one has it (g), when
they are more than a small height apart; the one overtaken has it (f);
head-on, both alter course to the right (e); converging, the one on the
other's right has it (d).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..airspace.airport import Runway
from ..types import AircraftState

FINAL_LENGTH_M = 3000.0       # how far out a straight final counts as "on final approach"
FINAL_HALF_WIDTH_M = 300.0
FINAL_ALIGNED_RAD = math.radians(30)
LEVEL_BAND_M = 30.0           # ~100 ft: closer in height than this, "lower" decides nothing
HEAD_ON_RAD = math.radians(15)
REAR_SECTOR_RAD = math.radians(110)   # behind the beam: the overtaking sector


@dataclass(frozen=True)
class Verdict:
    gives_way: tuple[str, ...]     # the aircraft that had to keep clear (both when head-on)
    rule: str                      # final approach | lower on approach | overtaking | head-on | converging | diverging


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _relative_bearing(own: AircraftState, other: AircraftState) -> float:
    """Where `other` is seen from `own` (rad, 0 ahead, positive right)."""
    return _wrap(math.atan2(other.east - own.east, other.north - own.north) - own.heading)


def on_final(s: AircraftState, runway: Runway) -> bool:
    u, v = runway.to_runway(s.east, s.north)
    return (-FINAL_LENGTH_M <= float(u) <= 0.0 and abs(float(v)) <= FINAL_HALF_WIDTH_M
            and abs(_wrap(s.heading - runway.heading)) <= FINAL_ALIGNED_RAD)


def judge(a_id: str, a: AircraftState, a_runway: Runway,
          b_id: str, b: AircraftState, b_runway: Runway) -> Verdict:
    """Both aircraft are approaching to land (on their own runways)."""
    fa, fb = on_final(a, a_runway), on_final(b, b_runway)
    if fa != fb:
        return Verdict((b_id,) if fa else (a_id,), "final approach")
    if abs(a.alt - b.alt) > LEVEL_BAND_M:
        return Verdict((a_id,) if a.alt > b.alt else (b_id,), "lower on approach")
    rb_a, rb_b = _relative_bearing(a, b), _relative_bearing(b, a)
    if abs(rb_a) < HEAD_ON_RAD and abs(rb_b) < HEAD_ON_RAD:
        return Verdict((a_id, b_id), "head-on")
    if abs(rb_b) > REAR_SECTOR_RAD and abs(rb_a) < math.pi - REAR_SECTOR_RAD:
        return Verdict((a_id,), "overtaking")         # a closes on b from behind
    if abs(rb_a) > REAR_SECTOR_RAD and abs(rb_b) < math.pi - REAR_SECTOR_RAD:
        return Verdict((b_id,), "overtaking")
    right = tuple(i for i, rb in ((a_id, rb_a), (b_id, rb_b)) if 0.0 < rb < REAR_SECTOR_RAD)
    return Verdict(right, "converging") if right else Verdict((), "diverging")
