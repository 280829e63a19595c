"""Training samples for the social model from TrajAir scenes (real or ours).

Every `stride_s` seconds, every airborne aircraft with 20 s of past and at
least 20 s of future becomes a sample: its features (companion.sorts.encode_features, with
all other aircraft present at that second as neighbours), its goal, and the
label (the primitive that best matches its next 20 s). Goals are read from
how the track ends: low over a runway's threshold area, lined up: that
runway; far out: the exit sector; still in the area when the scene ends:
the runway the wind favours.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..airspace.airport import Airport
from ..trajair import Scene, TrajAirError, to_local_track
from ..sorts import (EXIT_SECTORS, FeatureLayout, PrimitiveSet, encode_features, future_to_ego, goal_index,
                     pattern_sides, primitive_errors)

HISTORY = 20
FUTURE = 20
TARGET_SCALE_M = 25.0   # primitives within ~25 m of the best share the target


@dataclass
class Samples:
    ego: np.ndarray          # (M, E) float32
    nbr: np.ndarray          # (M, K, 9) float32
    mask: np.ndarray         # (M, K) bool
    label: np.ndarray        # (M,) int64, the best-matching primitive
    label_error: np.ndarray  # (M,) m, how well it matches
    target: np.ndarray       # (M, A) float32, soft target p ∝ exp(-error / target_scale)
    now: np.ndarray          # (M, 3) position now (local m)
    history: np.ndarray      # (M, 21, 3) the agent's last 20 s
    future: np.ndarray       # (M, 60, 3) the next 60 s (NaN past the end of the track)
    future_ego: np.ndarray   # (M, 30, 3) float32 km, the same every 2 s in the agent's frame
    wind: np.ndarray         # (M, 2)
    scene: np.ndarray        # (M,) scene number
    side: np.ndarray         # (M,) -1 where the runway-frame features mirror the agent (a right-hand pattern)

    def __len__(self) -> int:
        return len(self.label)

    def subset(self, sel) -> "Samples":
        return Samples(*(getattr(self, f)[sel] for f in self.__dataclass_fields__))

    @staticmethod
    def concat(parts: list["Samples"]) -> "Samples":
        """One set from several (airports, say); scene numbers stay unique."""
        if len(parts) == 1:
            return parts[0]
        offset, scenes = 0, []
        for p in parts:
            scenes.append(p.scene + offset)
            offset += int(p.scene.max()) + 1 if len(p) else 0
        fields = {f: np.concatenate([getattr(p, f) for p in parts]) for f in Samples.__dataclass_fields__}
        fields["scene"] = np.concatenate(scenes)
        return Samples(**fields)


def wind_from_components(frame, headwind: float, crosswind: float) -> np.ndarray:
    """Inverse of trajair.wind_components: (east, north) air velocity."""
    s, c = math.sin(frame.x_bearing_rad), math.cos(frame.x_bearing_rad)
    along, left = -headwind, crosswind
    return np.array([along * s - left * c, along * c + left * s])


def infer_goal(track: np.ndarray, airport: Airport, favoured_runway: str) -> str:
    if len(track) < 3:
        return favoured_runway
    end = track[-1]
    for rw in airport.runways:
        u, v = rw.to_runway(end[0], end[1])
        d = track[-1, :2] - track[-3, :2]
        aligned = abs(math.remainder(math.atan2(d[0], d[1]) - rw.heading, 2 * math.pi)) < math.radians(30)
        if -1500 < u < rw.length and abs(v) < 300 and end[2] - airport.field_elevation < 150 and aligned:
            return rw.ident
    if math.hypot(end[0], end[1]) > 8000:
        b = math.atan2(end[0], end[1]) % (2 * math.pi)
        return f"exit:{int(round(b / (2 * math.pi / EXIT_SECTORS))) % EXIT_SECTORS}"
    return favoured_runway


def scene_samples(scene: Scene, scene_no: int, airport: Airport, layout: FeatureLayout,
                  primitives: PrimitiveSet, stride_s: int = 2) -> list[dict]:
    frame = airport.trajair_frame
    ids = sorted(scene.tracks)
    lo, hi = scene.first_frame, scene.last_frame
    T = hi - lo + 1
    pos = np.full((len(ids), T, 3), np.nan)
    wind_rows = np.zeros((T, 2))
    for k, ident in enumerate(ids):
        frames, xyz, wind = scene.tracks[ident]
        pos[k, frames - lo] = to_local_track(frame, xyz)
        wind_rows[frames - lo] = wind
    mean_wind = wind_from_components(frame, *np.mean(wind_rows, axis=0))
    favoured = airport.active_runway(mean_wind).ident
    goals = []
    for k in range(len(ids)):
        valid = ~np.isnan(pos[k, :, 0])
        goals.append(goal_index(layout, infer_goal(pos[k, valid], airport, favoured)))
    goals = np.array(goals)
    sides = pattern_sides(layout, airport, goals)
    out = []
    for t in range(HISTORY, T - FUTURE, stride_s):
        present = [k for k in range(len(ids)) if not np.isnan(pos[k, t, 0])]
        if not present:
            continue
        wind = wind_from_components(frame, *wind_rows[t])
        tracks = np.stack([_history(pos[k], t) for k in present])
        for row, k in enumerate(present):
            full = pos[k, t - HISTORY:t + FUTURE + 1]
            if np.isnan(full).any() or pos[k, t, 2] - airport.field_elevation < 15.0:
                continue           # not 20 s each side, or on the runway
            errors = primitive_errors(primitives, tracks[row], pos[k, t + 1:t + FUTURE + 1], wind)
            label = int(np.argmin(errors))
            ego, nbr, mask = encode_features(layout, airport, tracks, goals[present], wind, [row])
            fut = np.full((60, 3), np.nan)
            n = min(60, T - 1 - t)
            fut[:n] = pos[k, t + 1:t + 1 + n]
            soft = np.exp(-(errors - errors[label]) / TARGET_SCALE_M)
            out.append({"ego": ego[0], "nbr": nbr[0], "mask": mask[0], "label": label,
                        "label_error": errors[label], "target": soft / soft.sum(),
                        "now": pos[k, t], "history": tracks[row],
                        "future": fut, "future_ego": future_to_ego(tracks[row], fut),
                        "wind": wind, "scene": scene_no, "side": sides[k]})
    return out


def _history(track: np.ndarray, t: int) -> np.ndarray:
    """The 21 samples up to t; missing early samples are extrapolated back at
    the earliest known velocity (as at inference for a newly seen aircraft)."""
    h = track[max(0, t - HISTORY):t + 1]
    h = h[~np.isnan(h[:, 0])]
    if len(h) >= HISTORY + 1:
        return h[-(HISTORY + 1):]
    if len(h) == 1:
        return np.repeat(h, HISTORY + 1, axis=0)
    v = h[1] - h[0]
    missing = HISTORY + 1 - len(h)
    back = h[0] - v * np.arange(missing, 0, -1)[:, None]
    return np.concatenate([back, h])


def build_samples(scenes: list[Scene], airport: Airport, layout: FeatureLayout,
                  primitives: PrimitiveSet, stride_s: int = 2, progress=None) -> Samples:
    rows = []
    for no, sc in enumerate(scenes):
        rows.extend(scene_samples(sc, no, airport, layout, primitives, stride_s))
        if progress:
            progress()
    if not rows:
        raise TrajAirError("no training samples: the scenes hold no airborne track with "
                         f"{HISTORY} s of past and {FUTURE} s of future")
    stack = lambda k, dt=None: np.stack([r[k] for r in rows]).astype(dt) if dt else np.stack([r[k] for r in rows])  # noqa: E731
    return Samples(stack("ego", np.float32), stack("nbr", np.float32), stack("mask", bool),
                   stack("label", np.int64), stack("label_error", float), stack("target", np.float32),
                   stack("now"),
                   stack("history"), stack("future"), stack("future_ego", np.float32), stack("wind"),
                   stack("scene", np.int64), stack("side", float))
