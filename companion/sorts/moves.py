"""Which of another aircraft's moves to keep clear of: its likely ones (the
social module's, the pattern's, and carrying on as it is), or one standing
for each of them all."""
from __future__ import annotations

import math

import numpy as np

from ..types import AircraftState
from ..units import G
from .primitives import PrimitiveSet


def every_move(prims: PrimitiveSet, horizontal_only: bool) -> np.ndarray:
    """Indices standing for every move: one per horizontal family when only
    horizontal separation counts (the others differ only in climb)."""
    return prims.family_first if horizontal_only else np.arange(prims.size)


def likely_moves(prims: PrimitiveSet, p_s: np.ndarray, p_r: np.ndarray, k: int, horizontal_only: bool,
                 state: AircraftState, by_family: bool = False) -> np.ndarray:
    """Indices of the k most likely primitives under the social module, the
    k best for following the reference (other pilots fly the pattern), and
    the one closest to what the aircraft is doing now (whatever a model
    predicts, it may just carry on). For a horizontal-only separation check
    one primitive per airspeed/bank family is enough: the others differ
    only in climb."""
    vh = max(state.horizontal_speed, 1.0)
    as_is = prims.nearest(state.airspeed, math.atan(state.turn_rate * vh / G), state.climb_rate)
    if by_family:       # the k turn families with the most social mass, each's likeliest member
        fam = prims.family
        mass = np.bincount(fam, weights=p_s)
        social = [int(np.flatnonzero(fam == f)[np.argmax(p_s[fam == f])])
                  for f in np.argsort(-mass)[:k]]
    else:
        social = np.argsort(-p_s)[:k]
    idx = np.union1d(np.union1d(social, np.argsort(-p_r)[:k]), [as_is])
    if horizontal_only:
        _, first = np.unique(prims.family[idx], return_index=True)
        idx = idx[first]
    return idx
