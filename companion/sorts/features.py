"""Inputs and labels of the learned social model: one definition for
training (TrajAir tracks) and for inference (the planner's scenes).

For each agent, everything is expressed in its own frame (forward along its
ground track, left, up; km), so the model learns how pilots move relative
to where they are going, not where on a map they are. Two layouts:

  version 2, the runway frame (the default; one model serves every airport
  file): the scene is mirrored so that the agent's pattern is always a
  left-hand one (a right-hand pattern is the mirror image of a left-hand
  one: lateral axes, turn rates and banks change sign, and the model's
  output is mirrored back), and the goal runway is described by its own
  geometry, not by its name:
    ego (E = 47):  10 past positions (every 2 s over 20 s), ground speed,
                   climb rate, turn rate, height above the field, the goal
                   point and direction (the runway's threshold and heading,
                   or the exit), landing or leaving, the wind, where it is
                   in the goal runway's frame (along the landing direction,
                   toward the pattern side, height above pattern altitude)
                   and its track relative to the runway's heading
  version 1, KBTP's (read for old weights files): no mirroring; the goal as
  a one-hot over the airport's runways and 8 exit sectors, and the traffic
  side (E = 42 + G).
  neighbours (K x 9), both: the K nearest others within the radius:
                   relative position now and 10 s ago, relative velocity
The label is the primitive whose track (flown from the agent's state, with
the wind) best matches what the agent actually flew over the next 20 s.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..airspace.airport import Airport
from .primitives import PrimitiveSet, track_errors

FIXED_AIRPORT, RUNWAY_FRAME = 1, 2     # the layouts (above)
FEATURE_VERSION = RUNWAY_FRAME          # what training writes
EXIT_SECTORS = 8
RUNWAY_FRAME_EGO_DIM = 30 + 3 + 1 + 3 + 2 + 1 + 2 + 3 + 2


@dataclass(frozen=True)
class FeatureLayout:
    version: int = FEATURE_VERSION
    history_s: int = 20
    history_step_s: int = 2
    neighbours: int = 4
    radius_m: float = 6000.0
    runways: tuple[str, ...] = ()     # the airport flown at: goal indices (fixed in a version-1 file)

    @property
    def goals(self) -> int:
        return len(self.runways) + EXIT_SECTORS

    @property
    def airport_independent(self) -> bool:
        return self.version >= RUNWAY_FRAME

    @property
    def ego_dim(self) -> int:
        if self.airport_independent:
            return RUNWAY_FRAME_EGO_DIM
        return 3 * (self.history_s // self.history_step_s) + 3 + 1 + 3 + 2 + 1 + 2 + self.goals

    nbr_dim = 9

    def to_dict(self) -> dict:
        """What a weights file records: the runways only where they are part of the layout."""
        d = asdict(self)
        d["runways"] = list(self.runways)
        if self.airport_independent:
            del d["runways"]
        return d

    @staticmethod
    def for_airport(airport: Airport, version: int = FEATURE_VERSION) -> "FeatureLayout":
        return FeatureLayout(version=version, runways=tuple(r.ident for r in airport.runways))


def goal_index(layout: FeatureLayout, goal: str) -> int:
    """A runway ident lands there; 'exit:k' leaves through sector k (of 8,
    clockwise from north)."""
    if goal.startswith("exit:"):
        return len(layout.runways) + int(goal[5:]) % EXIT_SECTORS
    return layout.runways.index(goal)


def _frame(track: np.ndarray):
    """(heading, forward unit, left unit) from the last 2 s of a 1-Hz track."""
    d = track[-1, :2] - track[-3, :2]
    heading = math.atan2(d[0], d[1]) if np.hypot(*d) > 1e-3 else 0.0
    fwd = np.array([math.sin(heading), math.cos(heading)])
    return heading, fwd, np.array([-fwd[1], fwd[0]])


def _rot(v, fwd, left):
    """(..., 2) east/north -> (..., 2) forward/left; fwd and left (..., 2)
    broadcast against v (one frame, or one per row)."""
    return np.stack([v[..., 0] * fwd[..., 0] + v[..., 1] * fwd[..., 1],
                     v[..., 0] * left[..., 0] + v[..., 1] * left[..., 1]], axis=-1)


def encode(layout: FeatureLayout, airport: Airport, tracks: np.ndarray, goals: np.ndarray,
           wind_en, which: np.ndarray | None = None):
    """Features for agents `which` (default all) of one scene.

    tracks: (N, H+1, 3) 1-Hz positions (local m) ending now, H = history_s.
    goals: (N,) goal indices. Returns ego (n, E), neighbours (n, K, 9), mask (n, K).

    The rows are computed together, as arrays over the agents asked for: the
    planner calls this at every node it expands, so per-agent numpy calls
    would cost more than the arithmetic. Each value comes from the same
    float64 operations, in the same order, as one agent at a time would."""
    which = np.arange(len(tracks)) if which is None else np.asarray(which, dtype=int)
    if layout.airport_independent:
        return _encode_runway_frame(layout, airport, tracks, goals, wind_en, which)
    n = len(which)
    H, step, K = layout.history_s, layout.history_step_s, layout.neighbours
    ego = np.zeros((n, layout.ego_dim), np.float32)
    nbr = np.zeros((n, K, layout.nbr_dim), np.float32)
    mask = np.zeros((n, K), bool)
    if n == 0:
        return ego, nbr, mask
    wind = np.asarray(wind_en, dtype=float)
    vel = (tracks[:, -1] - tracks[:, -3]) / 2.0                     # (N, 3) m/s over the last 2 s
    tr = tracks[which]                                              # (n, H+1, 3)
    heading, fwd, turn = _motion(tr)
    goal_pt = np.empty((n, 3))
    goal_dir = np.empty((n, 2))
    side = np.empty(n)
    for row in range(n):
        goal_pt[row], goal_dir[row], side[row] = _goal_geometry(airport, layout, int(goals[which[row]]))
    left = np.stack([-fwd[:, 1], fwd[:, 0]], axis=-1)
    f, l_ = fwd[:, None, :], left[:, None, :]                       # (n, 1, 2): broadcast over points
    past = tr[:, -1 - H:-1:step] - tr[:, -1:]                       # t-20, t-18, ..., t-2
    hist = np.concatenate([_rot(past[..., :2], f, l_), past[..., 2:3]], axis=-1) / 1000.0
    v = vel[which]
    rel_goal = goal_pt - tr[:, -1]
    g = np.asarray(goals)[which].astype(int)
    cols = [hist.reshape(n, -1),
            (np.hypot(v[:, 0], v[:, 1]) / 100.0)[:, None], (v[:, 2] / 10.0)[:, None],
            (turn / 4.0 * 10.0)[:, None],
            ((tr[:, -1, 2] - airport.field_elevation) / 1000.0)[:, None],
            _rot(rel_goal[:, :2], fwd, left) / 10000.0, (rel_goal[:, 2] / 10000.0)[:, None],
            _rot(goal_dir, fwd, left), side[:, None],
            _rot(np.broadcast_to(wind[:2], (n, 2)), fwd, left) / 10.0,
            np.eye(layout.goals)[g]]
    ego[:] = np.concatenate(cols, axis=1)
    _neighbours(layout, tracks, vel, which, fwd, left, nbr, mask)
    return ego, nbr, mask


def pattern_sides(layout: FeatureLayout, airport: Airport, goals: np.ndarray) -> np.ndarray:
    """(N,) +1 or -1 for each agent: -1 where the runway-frame layout mirrors
    it (it lands on a runway with right traffic), +1 elsewhere."""
    sides = np.ones(len(goals))
    if layout.airport_independent:
        for i, g in enumerate(np.asarray(goals, dtype=int)):
            if g < len(layout.runways):
                sides[i] = float(airport.runway(layout.runways[g]).pattern_side)
    return sides


def mirror_rows(p: np.ndarray, sides: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """Per-primitive rows (n, A) between the agents' mirrored frames and the
    real one (the same either way): the rows of side -1 take each
    primitive's value from its mirror image (PrimitiveSet.mirror)."""
    flip = np.asarray(sides) < 0
    if not flip.any():
        return p
    out = p.copy()
    out[flip] = p[flip][:, mirror]
    return out


def _encode_runway_frame(layout: FeatureLayout, airport: Airport, tracks: np.ndarray, goals: np.ndarray,
                         wind_en, which: np.ndarray):
    """The version-2 features (the module's docstring) of agents `which`."""
    n = len(which)
    H, step, K = layout.history_s, layout.history_step_s, layout.neighbours
    ego = np.zeros((n, layout.ego_dim), np.float32)
    nbr = np.zeros((n, K, layout.nbr_dim), np.float32)
    mask = np.zeros((n, K), bool)
    if n == 0:
        return ego, nbr, mask
    wind = np.asarray(wind_en, dtype=float)
    vel = (tracks[:, -1] - tracks[:, -3]) / 2.0
    tr = tracks[which]
    g = np.asarray(goals, dtype=int)[which]
    side = pattern_sides(layout, airport, g)                  # the mirror: -1 for a right-hand pattern
    heading, fwd, turn = _motion(tr)
    goal_pt = np.empty((n, 3))
    goal_dir = np.empty((n, 2))
    landing = (g < len(layout.runways)).astype(float)
    in_runway = np.zeros((n, 3))                              # (along, toward the pattern, above pattern alt)
    rel_heading = np.zeros((n, 2))
    for row in range(n):
        goal_pt[row], goal_dir[row], _ = _goal_geometry(airport, layout, int(g[row]))
        if landing[row]:
            rw = airport.runway(layout.runways[g[row]])
            u, v = rw.to_runway(tr[row, -1, 0], tr[row, -1, 1])
            in_runway[row] = (float(u), float(v), tr[row, -1, 2] - airport.pattern_altitude)
            d = (float(heading[row]) - rw.heading + math.pi) % (2 * math.pi) - math.pi
            rel_heading[row] = (math.sin(d) * side[row], math.cos(d))
    left = np.stack([-fwd[:, 1], fwd[:, 0]], axis=-1) * side[:, None]     # mirrored: the pattern on the left
    f, l_ = fwd[:, None, :], left[:, None, :]
    past = tr[:, -1 - H:-1:step] - tr[:, -1:]
    hist = np.concatenate([_rot(past[..., :2], f, l_), past[..., 2:3]], axis=-1) / 1000.0
    v = vel[which]
    rel_goal = goal_pt - tr[:, -1]
    ego[:] = np.concatenate([
        hist.reshape(n, -1),
        (np.hypot(v[:, 0], v[:, 1]) / 100.0)[:, None], (v[:, 2] / 10.0)[:, None],
        (turn * side / 4.0 * 10.0)[:, None],
        ((tr[:, -1, 2] - airport.field_elevation) / 1000.0)[:, None],
        _rot(rel_goal[:, :2], fwd, left) / 10000.0, (rel_goal[:, 2] / 10000.0)[:, None],
        _rot(goal_dir, fwd, left), landing[:, None],
        _rot(np.broadcast_to(wind[:2], (n, 2)), fwd, left) / 10.0,
        in_runway / 1000.0, rel_heading], axis=1)
    _neighbours(layout, tracks, vel, which, fwd, left, nbr, mask)
    return ego, nbr, mask


def _motion(tr: np.ndarray):
    """Per agent (n rows of 1-Hz tracks): heading (n,), forward unit (n, 2)
    and turn over the last 4 s (n,), with math's scalar functions."""
    n = len(tr)
    heading, turn, fwd = np.empty(n), np.empty(n), np.empty((n, 2))
    for row in range(n):
        heading[row], fwd[row], _ = _frame(tr[row])
        earlier = tr[row, -5, :2] - tr[row, -7, :2]
        t = (heading[row] - math.atan2(earlier[0], earlier[1])) if np.hypot(*earlier) > 1e-3 else 0.0
        turn[row] = (t + math.pi) % (2 * math.pi) - math.pi
    return heading, fwd, turn


def _neighbours(layout: FeatureLayout, tracks: np.ndarray, vel: np.ndarray, which: np.ndarray,
                fwd: np.ndarray, left: np.ndarray, nbr: np.ndarray, mask: np.ndarray) -> None:
    """Fill each row's K nearest others within the radius (nearest first), in
    that row's frame (`left` mirrored where the layout mirrors)."""
    now = tracks[:, -1]
    for row, i in enumerate(which):
        d = np.hypot(now[:, 0] - now[i, 0], now[:, 1] - now[i, 1])
        d[i] = np.inf
        order = [j for j in np.argsort(d) if d[j] < layout.radius_m][:layout.neighbours]
        if not order:
            continue
        k = len(order)
        rp = tracks[order, -1] - now[i]
        rp10 = tracks[order, -11] - now[i]
        rv = vel[order] - vel[i]
        fr, lr = fwd[row], left[row]
        nbr[row, :k] = np.concatenate([_rot(rp[:, :2], fr, lr) / 1000.0, rp[:, 2:3] / 1000.0,
                                       _rot(rp10[:, :2], fr, lr) / 1000.0, rp10[:, 2:3] / 1000.0,
                                       _rot(rv[:, :2], fr, lr) / 100.0, rv[:, 2:3] / 10.0],
                                      axis=1)[:, :layout.nbr_dim]
        mask[row, :k] = True


def _goal_geometry(airport: Airport, layout: FeatureLayout, g: int):
    """(goal point (3,), goal direction (2,), traffic side)"""
    if g < len(layout.runways):
        rw = airport.runway(layout.runways[g])
        return (np.array([rw.threshold[0], rw.threshold[1], airport.field_elevation]),
                rw.along, float(rw.pattern_side))
    b = 2 * math.pi * (g - len(layout.runways)) / EXIT_SECTORS
    out = np.array([math.sin(b), math.cos(b)])
    return np.array([12000 * out[0], 12000 * out[1], airport.pattern_altitude]), out, 0.0


FUTURE_POINTS = 30      # the continuous head: every 2 s for 60 s
FUTURE_STEP_S = 2


def future_to_ego(track_now: np.ndarray, future: np.ndarray) -> np.ndarray:
    """(T, 3) local future (1 Hz, T >= 60) -> (30, 3) km in the agent's frame,
    every 2 s (NaN stays NaN)."""
    _, fwd, left = _frame(track_now)
    pts = future[FUTURE_STEP_S - 1:FUTURE_POINTS * FUTURE_STEP_S:FUTURE_STEP_S] - track_now[-1]
    return np.concatenate([_rot(pts[:, :2], fwd, left), pts[:, 2:3]], axis=1) / 1000.0


def ego_to_local(track_now: np.ndarray, ego_km: np.ndarray) -> np.ndarray:
    """Inverse of future_to_ego: (..., 3) km in the agent's frame -> local m."""
    _, fwd, left = _frame(track_now)
    m = np.asarray(ego_km) * 1000.0
    east = m[..., 0] * fwd[0] + m[..., 1] * left[0]
    north = m[..., 0] * fwd[1] + m[..., 1] * left[1]
    return np.stack([east, north, m[..., 2]], axis=-1) + track_now[-1]


def air_heading(track: np.ndarray, wind_en) -> float:
    """Heading through the air from a ground track's last 2 s and the wind."""
    v = (track[-1, :2] - track[-3, :2]) / 2.0 - np.asarray(wind_en)[:2]
    return math.atan2(v[0], v[1])


def primitive_errors(primitives: PrimitiveSet, track_now: np.ndarray, future: np.ndarray,
                     wind_en, vertical_weight: float = 2.0) -> np.ndarray:
    """(A,) mean distance (m) of each primitive, flown from the end of
    `track_now` (at least 3 samples) in the wind, from `future` (T, 3)."""
    p = track_now[-1]
    pos, _ = primitives.rollout(p[0], p[1], p[2], air_heading(track_now, wind_en), wind_en)
    return track_errors(pos[0], future, vertical_weight)


def primitive_signature(primitives: PrimitiveSet) -> dict:
    """What a weights file must match: the primitive set it was trained for."""
    return {"size": primitives.size, "duration_s": primitives.duration,
            "samples": len(primitives.times),
            "airspeed": np.round(primitives.airspeed, 4).tolist(),
            "bank": np.round(primitives.bank, 5).tolist(),
            "climb_rate": np.round(primitives.climb_rate, 4).tolist()}
