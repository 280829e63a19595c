"""Reference module p_r (paper Eq. 2): how well each primitive follows the
agent's reference path.

It gives two views of one measurement, the mean distance e_a of primitive
a's track from the carrots: the distribution p_r ∝ exp(-e_a / temperature)
(the ablation's blend, a prior), and the adherence exp(-e_a / value_scale)
in (0, 1], the "expected value according to the reference path" that the
tree's P_R term averages (Eq. 6).

The reference code (sorts.md §6) derives a desired speed, vertical rate and
an L1 bank angle from a look-ahead point and compares primitives on those
three numbers with ad-hoc weights. We compare the primitives' *tracks* with
where the reference says the aircraft should be at the same sample times
(carrots advanced along the path at its planned speeds from the closest
point). That captures speed, turn and climb in one metric, in metres.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Section
from ..refpath import ReferencePath
from ..types import AircraftState
from .primitives import PrimitiveSet, error_distribution, track_errors


@dataclass(frozen=True)
class ReferenceParams:
    temperature: float        # m, of the distribution
    value_scale: float        # m, of the adherence value
    vertical_weight: float
    heading_weight: float     # m, for matching the closest point of a path

    @staticmethod
    def from_section(sec: Section) -> "ReferenceParams":
        p = ReferenceParams(sec.number("temperature_m", required=True, min=1.0),
                            sec.number("value_scale_m", required=True, min=1.0),
                            sec.number("vertical_weight", 1.0, min=0.0),
                            sec.number("heading_match_m", 1000.0, min=0.0))
        sec.done()
        return p


class ReferenceModule:
    def __init__(self, params: ReferenceParams, primitives: PrimitiveSet):
        self.params = params
        self.primitives = primitives

    def carrots(self, state: AircraftState, path: ReferencePath) -> np.ndarray:
        """Where the reference wants the aircraft at each sample time (T, 3)."""
        k = path.nearest_index(state.east, state.north, state.heading, self.params.heading_weight)
        return path.positions_at_times(path.time[k] + self.primitives.times)

    def errors(self, state: AircraftState, path: ReferencePath, tracks: np.ndarray) -> np.ndarray:
        """Mean distance (m) of each primitive's track (A, T+1, 3) from the carrots."""
        return track_errors(tracks, self.carrots(state, path), self.params.vertical_weight)

    def action_distribution(self, state: AircraftState, path: ReferencePath,
                            tracks: np.ndarray) -> np.ndarray:
        """p_r over primitives; `tracks` is the agent's rollout (A, T+1, 3)."""
        return error_distribution(self.errors(state, path, tracks), self.params.temperature)

    def adherence(self, errors: np.ndarray) -> np.ndarray:
        return np.exp(-errors / self.params.value_scale)
