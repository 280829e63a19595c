"""The scene a decision is made from, for the companion app (ownship from
the autopilot, traffic from ADS-B) and the SITL's in-process planners (the
tracks come from companion.track)."""
from __future__ import annotations

from typing import Iterable

from ..types import Agent, Scene


def build_scene(time: float, ego: Agent, others: Iterable[Agent], wind_en=(0.0, 0.0),
                nearest: int | None = None) -> Scene:
    """The scene of one decision: the ego, the other aircraft (only the
    `nearest` closest to the ego when given, nearest first), the wind."""
    others = list(others)
    if nearest is not None:
        e, n = ego.state.east, ego.state.north
        others.sort(key=lambda a: (a.state.east - e) ** 2 + (a.state.north - n) ** 2)
        others = others[:nearest]
    return Scene(time, ego, tuple(others), (float(wind_en[0]), float(wind_en[1])))
