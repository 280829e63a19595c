"""One decision's search state, passed explicitly to every step of the
search (as mctx passes its tree): nothing of it is kept on the planner."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..airspace.airport import Runway
from ..airspace.refpath import ReferencePath
from ..rules.separation import excursion, violates
from ..types import Agent, AircraftState, Scene
from .background import Background
from .context import PlanningContext
from .params import MctsParams


@dataclass
class Search:
    """One decision's state, passed to every step of the search: the scene,
    the playing pair (the ego and its partner), their runways and reference
    paths, and the aircraft in the background."""
    ctx: PlanningContext
    scene: Scene
    partner: Agent | None
    runways: tuple[Runway, Runway | None]
    paths: tuple[ReferencePath, ReferencePath | None]
    background: Background
    partner_strip: bool            # the partner lands on the ego's strip (either direction)
    runway_index: int              # the ego's runway: the cost map's wind class
    _reach_of: tuple = field(default=(None, None), repr=False)   # (rollout, its excursion): once per node

    @property
    def params(self) -> MctsParams:
        return self.ctx.params.mcts

    @property
    def horizontal_only(self) -> bool:
        return math.isinf(self.ctx.params.separation.vertical)

    def rollout(self, s: AircraftState):
        return self.ctx.primitives.rollout_state(s, self.scene.wind_en)

    def clear_of_each(self, pos: np.ndarray, *others: np.ndarray | None) -> list[np.ndarray | None]:
        """For each group of tracks in `others`, (A,) the primitive tracks that
        keep separation from all of that group (None for a group that is None).
        One separation check covers every group: at a node, the per-call cost
        of a check is more than its arithmetic."""
        groups = [o for o in others if o is not None]
        if not groups:
            return [None] * len(others)
        if pos is not self._reach_of[0]:
            self._reach_of = (pos, excursion(pos)[:, None])
        hit = violates(pos[:, None], np.concatenate(groups)[None], self.ctx.params.separation,
                       self._reach_of[1])
        out, at = [], 0
        for o in others:
            if o is None:
                out.append(None)
                continue
            out.append(~hit[:, at:at + len(o)].any(axis=1))
            at += len(o)
        return out
