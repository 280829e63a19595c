"""A reference path: a time-parameterised 3-D polyline in the local frame.

It is what the reference module steers toward, what the reference error is
measured against, and what the cost map is built from. It comes from the
FAA pattern builder (airport.py) or from a recorded TrajAir track.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ReferencePath:
    points: np.ndarray        # (K, 3) east, north, alt MSL (m)
    speed: np.ndarray         # (K,) m/s airspeed planned at each point
    leg: np.ndarray           # (K,) int index into `leg_names`
    leg_names: tuple[str, ...]
    runway: str               # ident of the runway the path lands on ('' if none)

    def __post_init__(self):
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
            raise ValueError(f"reference path needs (K>=2, 3) points, got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("reference path holds non-finite points")
        speed = np.broadcast_to(np.asarray(self.speed, dtype=float), (len(pts),)).copy()
        if np.any(speed <= 0) or not np.all(np.isfinite(speed)):
            raise ValueError("reference path speeds must be positive and finite")
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "speed", speed)
        object.__setattr__(self, "leg", np.asarray(self.leg, dtype=int))
        seg = np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1)
        dist = np.concatenate([[0.0], np.cumsum(seg)])
        # time to fly each segment at the mean of its end speeds
        dt = seg / (0.5 * (speed[1:] + speed[:-1]))
        object.__setattr__(self, "distance", dist)
        object.__setattr__(self, "time", np.concatenate([[0.0], np.cumsum(dt)]))
        track = np.arctan2(np.diff(pts[:, 0]), np.diff(pts[:, 1]))
        object.__setattr__(self, "track", np.concatenate([track, track[-1:]]))

    # derived in __post_init__
    distance: np.ndarray = field(init=False, repr=False)   # (K,) m along the path, horizontal
    time: np.ndarray = field(init=False, repr=False)       # (K,) s to fly to each point
    track: np.ndarray = field(init=False, repr=False)      # (K,) rad compass track leaving each point

    @property
    def length(self) -> float:
        return float(self.distance[-1])

    def nearest_index(self, east: float, north: float, heading: float | None = None,
                      heading_weight_m: float = 0.0, hint: int | None = None,
                      behind_s: float = 10.0, ahead_s: float = 45.0) -> int:
        """Index of the closest point, penalising points whose track disagrees
        with `heading`. With a `hint` (the index found last time) only points
        from `behind_s` before to `ahead_s` after it are searched, so progress
        along a path that passes near itself (a teardrop, a crossover above
        the downwind) never jumps back to an earlier leg."""
        lo, hi = 0, len(self.points)
        if hint is not None:
            t0 = self.time[min(max(hint, 0), len(self.points) - 1)]
            lo = int(np.searchsorted(self.time, t0 - behind_s, side="left"))
            hi = int(np.searchsorted(self.time, t0 + ahead_s, side="right"))
        pts = self.points[lo:hi]
        d = np.hypot(pts[:, 0] - east, pts[:, 1] - north)
        if heading is not None and heading_weight_m > 0:
            d = d + heading_weight_m * (1.0 - np.cos(self.track[lo:hi] - heading))
        return lo + int(np.argmin(d))

    def positions_at_times(self, t: np.ndarray) -> np.ndarray:
        """Positions (len(t), 3) at path times t (s), clamped to the ends."""
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.time[-1])
        return np.stack([np.interp(t, self.time, self.points[:, i]) for i in range(3)], axis=-1)

    def distance_to(self, query: np.ndarray) -> np.ndarray:
        """3-D distance (m) from each query point (M, 3) to the polyline."""
        q = np.asarray(query, dtype=float)[:, None, :]            # (M, 1, 3)
        a = self.points[:-1][None]                                 # (1, K-1, 3)
        ab = (self.points[1:] - self.points[:-1])[None]
        denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-12)
        s = np.clip(np.sum((q - a) * ab, axis=-1) / denom, 0.0, 1.0)
        closest = a + s[..., None] * ab
        return np.min(np.linalg.norm(q - closest, axis=-1), axis=1)

    def leg_at(self, index: int) -> str:
        return self.leg_names[int(self.leg[index])]

    @staticmethod
    def from_track(points: np.ndarray, times: np.ndarray, runway: str = "",
                   min_speed: float = 15.0) -> "ReferencePath":
        """A recorded track (e.g. TrajAir, 1 Hz) as a reference: speeds come
        from the recorded timing."""
        pts = np.asarray(points, dtype=float)
        times = np.asarray(times, dtype=float)
        if len(pts) < 2 or len(times) != len(pts):
            raise ValueError("a recorded reference needs >= 2 points with one time each")
        if np.any(np.diff(times) <= 0):
            raise ValueError("recorded reference times must increase")
        step = np.linalg.norm(np.diff(pts[:, :2], axis=0), axis=1) / np.diff(times)
        speed = np.maximum(np.concatenate([step[:1], 0.5 * (step[1:] + step[:-1]), step[-1:]]),
                           min_speed)
        return ReferencePath(pts, speed, np.zeros(len(pts), int), ("recorded",), runway)
