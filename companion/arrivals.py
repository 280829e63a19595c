"""Arrival situations on a ring around the airport (the paper's self-play
spawn): shared by the self-play experiment and the planner benchmark."""
from __future__ import annotations

import math

import numpy as np

from .airport import Airport
from .types import AircraftState


def ring_bearings(rng: np.random.Generator, n: int, min_separation: float) -> list[float]:
    """n distinct bearings (rad), at least `min_separation` apart, random order."""
    if n * min_separation > 2 * math.pi:
        raise ValueError(f"cannot place {n} agents {math.degrees(min_separation):.0f} deg apart")
    for _ in range(10000):
        b = np.sort(rng.uniform(0, 2 * math.pi, n))
        gaps = np.diff(np.concatenate([b, b[:1] + 2 * math.pi]))
        if n < 2 or gaps.min() >= min_separation:
            return [float(x) for x in rng.permutation(b)]
    raise RuntimeError(f"could not draw {n} bearings {math.degrees(min_separation):.0f} deg apart")


def ring_arrival(airport: Airport, bearing: float, radius: float, height_agl: float,
                 airspeed: float) -> AircraftState:
    """An aircraft on the ring at `bearing` from the airport, heading for it."""
    return AircraftState(0.0, radius * math.sin(bearing), radius * math.cos(bearing),
                         airport.field_elevation + height_agl,
                         (bearing + math.pi) % (2 * math.pi), airspeed)
