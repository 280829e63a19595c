"""Efficiency figures of one flight, from its track sampled once a second:
how far it flew against its reference, and how many 360s it made."""
from __future__ import annotations

import math

import numpy as np

from companion.airspace.refpath import ReferencePath

ORBIT_TURN_DEG = 340.0      # a 360 is this much heading change in one direction ...
ORBIT_WINDOW_S = 240.0      # ... within this long (a standard-rate 360 takes 120 s; a pattern turns
                            # 225 deg from the 45-deg entry to final over several minutes)


def track_length(track) -> float:
    """Horizontal length (m) of a track of (T, >=2) positions."""
    p = np.asarray(track, dtype=float)
    if len(p) < 2:
        return 0.0
    return float(np.sum(np.hypot(*np.diff(p[:, :2], axis=0).T)))


def reference_length(path: ReferencePath) -> float:
    """Horizontal length (m) of a reference path up to the threshold (the rollout left out)."""
    names = list(path.leg_names)
    if "rollout" in names:
        at = np.flatnonzero(path.leg == names.index("rollout"))
        if len(at):
            return float(path.distance[at[0]])
    return path.length


def count_orbits(track, dt_s: float = 1.0) -> int:
    """360s in a track: each time the heading turns ORBIT_TURN_DEG in one
    direction within ORBIT_WINDOW_S (counted once, then searched again after it)."""
    p = np.asarray(track, dtype=float)
    if len(p) < 3:
        return 0
    step = np.diff(p[:, :2], axis=0)
    moving = np.hypot(step[:, 0], step[:, 1]) > 0.5
    if moving.sum() < 2:
        return 0
    heading = np.unwrap(np.arctan2(step[moving, 0], step[moving, 1]))
    window = max(int(round(ORBIT_WINDOW_S / dt_s)), 1)
    need = math.radians(ORBIT_TURN_DEG)
    count, i, n = 0, 0, len(heading)
    while i < n - 1:
        ahead = heading[i + 1: i + 1 + window] - heading[i]
        hit = np.flatnonzero(np.abs(ahead) >= need)
        if len(hit):
            count += 1
            i += 1 + int(hit[0])
        else:
            i += 1
    return count
