"""Arrival situations on a ring around the airport (the paper's self-play
spawn): shared by the self-play experiment and the planner benchmark."""
from __future__ import annotations

import math

import numpy as np

from .airport import Airport
from ..types import AircraftState


def ring_capacity(min_separation: float) -> int | None:
    """How many bearings fit on the ring `min_separation` (rad) apart (None: any number)."""
    return int(2 * math.pi / min_separation + 1e-9) if min_separation > 0 else None


def ring_bearings(rng: np.random.Generator, n: int, min_separation: float) -> list[float]:
    """n distinct bearings (rad), at least `min_separation` apart, random order."""
    room = ring_capacity(min_separation)
    if room is not None and n > room:
        raise ValueError(f"cannot place {n} agents {math.degrees(min_separation):.0f} deg apart "
                         f"(at most {room} fit on the ring)")
    for _ in range(200):
        b = np.sort(rng.uniform(0, 2 * math.pi, n))
        gaps = np.diff(np.concatenate([b, b[:1] + 2 * math.pi]))
        if n < 2 or gaps.min() >= min_separation:
            return [float(x) for x in rng.permutation(b)]
    # a crowded ring, where uniform draws almost never fit: the gaps are the
    # minimum plus a random share of the slack, from a random start
    slack = 2 * math.pi - n * min_separation
    gaps = min_separation + slack * rng.dirichlet(np.ones(n))
    b = (rng.uniform(0, 2 * math.pi) + np.concatenate([[0.0], np.cumsum(gaps[:-1])])) % (2 * math.pi)
    return [float(x) for x in rng.permutation(b)]


def ring_arrival(airport: Airport, bearing: float, radius: float, height_agl: float,
                 airspeed: float) -> AircraftState:
    """An aircraft on the ring at `bearing` from the airport, heading for it."""
    return AircraftState(0.0, radius * math.sin(bearing), radius * math.cos(bearing),
                         airport.field_elevation + height_agl,
                         (bearing + math.pi) % (2 * math.pi), airspeed)
