"""Social module p_s: a distribution over the primitives an agent will fly
next, given the scene (paper Eq. 1).

`SocialModule` is the interface the planners use. `ConstantVelocitySocial`
predicts that each aircraft keeps its current airspeed, turn rate and climb
rate for the next primitive duration, and turns that prediction into a
distribution over primitives by comparing tracks at aligned sample times
(the reference code pairs prediction samples with primitive times on
misaligned axes, sorts.md §11.4; we do not). The learned model replaces it
behind the same interface.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

from ..config import Section
from ..errors import CompanionError
from ..types import Scene
from .primitives import PrimitiveSet, error_distribution, track_errors


class SocialModelError(CompanionError, ValueError):
    """Weights missing, unreadable, or made for another setup."""


class SocialModule(Protocol):
    name: str

    def action_distributions(self, scene: Scene, agents: Sequence[int],
                             tracks: np.ndarray | None = None) -> np.ndarray:
        """(len(agents), A) probabilities; `agents` index scene.agents.
        `tracks` (len(agents), A, T+1, 3), when the caller has already rolled
        the agents' primitives out, saves doing it again."""


@dataclass(frozen=True)
class ConstantVelocityParams:
    temperature: float       # m
    vertical_weight: float

    @staticmethod
    def from_section(sec: Section) -> "ConstantVelocityParams":
        p = ConstantVelocityParams(sec.number("temperature_m", required=True, min=1.0),
                                   sec.number("vertical_weight", 1.0, min=0.0))
        return p


class ConstantVelocitySocial:
    name = "cv"

    def __init__(self, params: ConstantVelocityParams, primitives: PrimitiveSet):
        self.params = params
        self.primitives = primitives

    def action_distributions(self, scene: Scene, agents: Sequence[int],
                             tracks: np.ndarray | None = None) -> np.ndarray:
        everyone = scene.agents
        out = np.empty((len(agents), self.primitives.size))
        for row, i in enumerate(agents):
            s = everyone[i].state
            if tracks is None:
                mine = self.primitives.rollout_state(s, scene.wind_en)[0]
            else:
                mine = tracks[row]
            predicted = self.primitives.rollout_motion(s, scene.wind_en)[1:]
            err = track_errors(mine, predicted, self.params.vertical_weight)
            out[row] = error_distribution(err, self.params.temperature)
        return out
