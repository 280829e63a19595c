"""Separation between aircraft, checked as aviation checks it: every pair,
at equal times, each interval between two samples solved exactly for its
closest approach (companion.rules.separation holds the geometry).

One monitor serves the self-play experiment, the SITL's records, the
pattern-traffic scenes and the companion's own view of its traffic.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ..rules.separation import SeparationVolume, min_horizontal_distance, violates


@dataclass(frozen=True)
class PairCheck:
    """One pair over one interval: its closest horizontal approach and the
    volumes it was inside of at some instant."""
    t: float
    a: str
    b: str
    distance: float               # m, closest horizontal approach in the interval
    violated: frozenset[str]      # names of the volumes entered
    midpoint: tuple[float, float, float]


@dataclass
class SeparationMonitor:
    volumes: tuple[SeparationVolume, ...]
    min_separation: dict[str, float] = field(default_factory=dict)   # per aircraft, m
    pair_closest: dict[tuple[str, str], float] = field(default_factory=dict)   # per pair, m
    ever: dict[str, set[str]] = field(default_factory=dict)          # per aircraft: volumes ever entered
    seconds: Counter = field(default_factory=Counter)                # (aircraft, volume) -> intervals inside (any intruder)
    pair_intervals: Counter = field(default_factory=Counter)         # volume -> pair-intervals inside
    pairs: dict[str, set[tuple[str, str]]] = field(default_factory=dict)   # volume -> pairs that entered it
    encounters: Counter = field(default_factory=Counter)             # volume -> distinct entries
    first_loss: dict[str, dict] = field(default_factory=dict)        # per aircraft, per volume: where/when first
    _previous: dict[str, np.ndarray] = field(default_factory=dict)
    _inside: set = field(default_factory=set)                        # (pair, volume) inside last interval

    def start(self, positions: Mapping[str, np.ndarray]) -> None:
        """Where the aircraft are when the first interval begins."""
        self._previous = {k: np.asarray(v, dtype=float) for k, v in positions.items()}

    def update(self, t: float, positions: Mapping[str, np.ndarray]) -> list[PairCheck]:
        """Check every pair of `positions` over the interval since the last
        update (an aircraft new to the monitor starts where it is now).
        Returns the checks of the pairs that entered some volume."""
        now = {k: np.asarray(v, dtype=float) for k, v in positions.items()}
        ids = list(now)
        out = []
        inside: dict[str, set[str]] = {}          # this interval, per aircraft
        for i in range(len(ids)):
            for j in range(i + 1, len(ids)):
                a, b = ids[i], ids[j]
                ta = np.stack([self._previous.get(a, now[a]), now[a]])
                tb = np.stack([self._previous.get(b, now[b]), now[b]])
                d = float(min_horizontal_distance(ta, tb))
                for x in (a, b):
                    self.min_separation[x] = min(self.min_separation.get(x, math.inf), d)
                key2 = (min(a, b), max(a, b))
                self.pair_closest[key2] = min(self.pair_closest.get(key2, math.inf), d)
                hit = frozenset(v.name for v in self.volumes if violates(ta, tb, v))
                pair = (a, b)
                for v in self.volumes:
                    key = (pair, v.name)
                    if v.name in hit:
                        self.pair_intervals[v.name] += 1
                        self.pairs.setdefault(v.name, set()).add(pair)
                        if key not in self._inside:
                            self.encounters[v.name] += 1
                        self._inside.add(key)
                    else:
                        self._inside.discard(key)
                if not hit:
                    continue
                mid = tuple(float(x) for x in (0.5 * (now[a] + now[b])).round(1))
                check = PairCheck(t, a, b, d, hit, mid)
                out.append(check)
                for x in (a, b):
                    seen = self.ever.setdefault(x, set())
                    for name in hit:
                        if name not in seen:
                            self.first_loss.setdefault(x, {})[name] = {"t": t, "at": list(mid)}
                    seen |= hit
                    inside.setdefault(x, set()).update(hit)
        for x, names in inside.items():        # an interval counts once, whatever the intruders
            for name in names:
                self.seconds[(x, name)] += 1
        self._previous = now
        return out

    def entered(self, ident: str, volume: str) -> bool:
        return volume in self.ever.get(ident, ())

    def time_inside(self, ident: str, volume: str) -> int:
        """Intervals (seconds, at 1 Hz) the aircraft spent inside `volume` of anyone."""
        return int(self.seconds[(ident, volume)])

    def closest(self, ident: str) -> float | None:
        d = self.min_separation.get(ident)
        return None if d is None or math.isinf(d) else d
