"""Separation between tracks sampled on one shared clock.

Tracks are (..., T+1, 3) positions at equal times. Between samples motion is
taken as linear, and each interval is solved exactly for the closest point
of approach, so a fast crossing between two samples is not missed.

A volume is a cylinder: horizontal radius and vertical half-height. An
infinite half-height gives the paper's horizontal-only form.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SeparationVolume:
    name: str
    horizontal: float                 # m
    vertical: float = math.inf        # m half-height; inf = horizontal only

    def describe(self) -> str:
        if math.isinf(self.vertical):
            return f"{self.name}: < {self.horizontal:.0f} m horizontal"
        return (f"{self.name}: < {self.horizontal:.0f} m horizontal and "
                f"< {self.vertical / 0.3048:.0f} ft vertical")


def violates(a: np.ndarray, b: np.ndarray, volume: SeparationVolume,
             reach_a: np.ndarray | None = None) -> np.ndarray:
    """True where the two tracks are inside `volume` of each other at some
    instant of any interval. Shapes broadcast; result drops the last two axes.

    Most pairs are ruled out cheaply: first by bounding circles (each track
    stays within its largest excursion from its first sample), then by
    samples (between two samples the relative position moves at most
    |r1 - r0|, so the closest approach in an interval is at least
    (|r0| + |r1| - |r1 - r0|) / 2). Only the pairs left are solved exactly.
    `reach_a`, when the caller knows it, is a's excursion (see `excursion`)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ra = excursion(a) if reach_a is None else reach_a
    rb = excursion(b)
    gap = np.hypot(a[..., 0, 0] - b[..., 0, 0], a[..., 0, 1] - b[..., 0, 1])
    cand = gap <= ra + rb + volume.horizontal
    out = np.zeros(cand.shape, dtype=bool)
    if not cand.any():
        return out
    if a.ndim == b.ndim == cand.ndim + 2 and cand.ndim:
        # the candidate pairs' relative tracks (n, T+1, 3), gathered by index
        # (a broadcast axis indexed at 0): cheaper than masking broadcast copies
        idx = np.nonzero(cand)
        r = a[_gather(a, idx)] - b[_gather(b, idx)]
    else:
        shape = cand.shape + a.shape[-2:]
        r = np.broadcast_to(a, shape)[cand] - np.broadcast_to(b, shape)[cand]
    d = np.sqrt(r[..., 0] ** 2 + r[..., 1] ** 2)
    step = np.sqrt(np.sum((r[:, 1:, :2] - r[:, :-1, :2]) ** 2, axis=-1))
    near = np.min(0.5 * (d[:, :-1] + d[:, 1:] - step), axis=-1) < volume.horizontal
    hit = np.zeros(len(r), dtype=bool)
    if near.any():
        hit[near] = _violates_exact(r[near], volume)
    out[cand] = hit
    return out


def _gather(x: np.ndarray, idx: tuple) -> tuple:
    return tuple(i if n > 1 else np.zeros_like(i) for n, i in zip(x.shape[:-2], idx, strict=True))


def excursion(tracks: np.ndarray) -> np.ndarray:
    """Largest horizontal distance of any sample from the track's first one."""
    d = tracks[..., :, :2] - tracks[..., :1, :2]
    return np.sqrt(np.max(d[..., 0] ** 2 + d[..., 1] ** 2, axis=-1))


def _violates_exact(r: np.ndarray, volume: SeparationVolume) -> np.ndarray:
    """Exact check on relative tracks r (n, T+1, 3)."""
    r0, r1 = r[..., :-1, :], r[..., 1:, :]
    dr = r1 - r0
    # horizontal: |p0 + s dp|^2 < H^2  <=>  s in (lo_h, hi_h)
    qa = dr[..., 0] ** 2 + dr[..., 1] ** 2
    qb = 2.0 * (r0[..., 0] * dr[..., 0] + r0[..., 1] * dr[..., 1])
    qc = r0[..., 0] ** 2 + r0[..., 1] ** 2 - volume.horizontal ** 2
    disc = qb * qb - 4.0 * qa * qc
    moving = qa > 1e-12
    sq = np.sqrt(np.maximum(disc, 0.0))
    qa_safe = np.where(moving, qa, 1.0)
    lo_h = np.where(moving, (-qb - sq) / (2.0 * qa_safe), np.where(qc < 0, -np.inf, np.inf))
    hi_h = np.where(moving, (-qb + sq) / (2.0 * qa_safe), np.where(qc < 0, np.inf, -np.inf))
    no_root = moving & (disc <= 0.0)
    lo_h = np.where(no_root, np.inf, lo_h)
    hi_h = np.where(no_root, -np.inf, hi_h)
    lo, hi = np.maximum(lo_h, 0.0), np.minimum(hi_h, 1.0)
    if not math.isinf(volume.vertical):
        z0, dz = r0[..., 2], dr[..., 2]
        climbing = np.abs(dz) > 1e-12
        dz_safe = np.where(climbing, dz, 1.0)
        t1 = (-volume.vertical - z0) / dz_safe
        t2 = (volume.vertical - z0) / dz_safe
        inside = np.abs(z0) < volume.vertical
        lo_v = np.where(climbing, np.minimum(t1, t2), np.where(inside, -np.inf, np.inf))
        hi_v = np.where(climbing, np.maximum(t1, t2), np.where(inside, np.inf, -np.inf))
        lo, hi = np.maximum(lo, lo_v), np.minimum(hi, hi_v)
    return np.any(lo < hi, axis=-1)


def min_horizontal_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Closest horizontal approach (m) between two tracks over all intervals."""
    r = np.asarray(a, dtype=float)[..., :2] - np.asarray(b, dtype=float)[..., :2]
    r0, dr = r[..., :-1, :], np.diff(r, axis=-2)
    qa = np.sum(dr * dr, axis=-1)
    s = np.clip(-np.sum(r0 * dr, axis=-1) / np.maximum(qa, 1e-12), 0.0, 1.0)
    closest = r0 + s[..., None] * dr
    return np.min(np.linalg.norm(closest, axis=-1), axis=-1)


def time_to_closest_approach(p_a, v_a, p_b, v_b):
    """(tcpa s, horizontal distance at cpa m) for straight-line motion; tcpa
    is clipped at 0 for diverging pairs."""
    dp = np.asarray(p_b[:2], float) - np.asarray(p_a[:2], float)
    dv = np.asarray(v_b[:2], float) - np.asarray(v_a[:2], float)
    vv = float(dv @ dv)
    t = 0.0 if vv < 1e-9 else max(0.0, -float(dp @ dv) / vv)
    return t, float(np.linalg.norm(dp + dv * t))
