"""Reference module p_r (paper Eq. 2): how well each primitive follows the
agent's reference path.

p_r ∝ exp(-e_a / temperature), where e_a is the mean distance of primitive
a's track from the carrots plus a penalty for ending on another heading than
the path's (a constant-bank primitive that minimised distance alone would
over-turn a corner and the next would turn back: S-turns).

The reference code (sorts.md §6) derives a desired speed, vertical rate and
an L1 bank angle from a look-ahead point and compares primitives on those
three numbers with ad-hoc weights. We compare the primitives' *tracks* with
where the reference says the aircraft should be at the same sample times
(carrots advanced along the path at its planned speeds from the closest
point). That captures speed, turn and climb in one metric, in metres.
The closest point is searched near where the agent was last found, so
progress along the path is monotone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Section
from ..airspace.refpath import ReferencePath
from ..units import wrap_pi
from ..types import AircraftState
from .primitives import PrimitiveSet, error_distribution, track_errors


@dataclass(frozen=True)
class ReferenceParams:
    temperature: float        # m
    vertical_weight: float
    heading_weight: float     # m, for matching the closest point of a path
    end_heading_weight: float  # m per rad of heading error at the primitive's end

    @staticmethod
    def from_section(sec: Section) -> "ReferenceParams":
        p = ReferenceParams(sec.number("temperature_m", required=True, min=1.0),
                            sec.number("vertical_weight", 1.0, min=0.0),
                            sec.number("heading_match_m", 1000.0, min=0.0),
                            sec.number("end_heading_m_per_rad", 200.0, min=0.0))
        sec.done()
        return p


class ReferenceModule:
    def __init__(self, params: ReferenceParams, primitives: PrimitiveSet):
        self.params = params
        self.primitives = primitives

    def locate(self, state: AircraftState, path: ReferencePath, hint: int | None) -> int:
        """Index of the agent's progress along its path."""
        return path.nearest_index(state.east, state.north, state.heading,
                                  self.params.heading_weight, hint)

    def carrots(self, path: ReferencePath, index: int) -> np.ndarray:
        """Where the reference wants the aircraft at each sample time (T, 3)."""
        return path.positions_at_times(path.time[index] + self.primitives.times)

    def action_distribution(self, path: ReferencePath, index: int, tracks: np.ndarray,
                            headings: np.ndarray) -> np.ndarray:
        """p_r over primitives for an agent at `index` along `path`; `tracks`
        (A, T+1, 3) and `headings` (A, T+1) are its rollout."""
        carrots = self.carrots(path, index)
        errors = track_errors(tracks, carrots, self.params.vertical_weight)
        t_end = path.time[index] + self.primitives.times[-1]
        k_end = min(int(np.searchsorted(path.time, t_end)), len(path.points) - 1)
        mismatch = np.abs(wrap_pi(headings[:, -1] - path.track[k_end]))
        errors = errors + self.params.end_heading_weight * mismatch
        return error_distribution(errors, self.params.temperature)
