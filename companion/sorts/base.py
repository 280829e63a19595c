"""The planner's results and interface (as mctx's base.py holds its search's
types): the decision, the root's summary, the protocol every planner
(SoRTS, the ablation, the DAA baseline) answers to. No I/O."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..types import Scene

if TYPE_CHECKING:
    from .context import PlanningContext


def _frozen(a, dtype) -> np.ndarray:
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class RootSummary:
    """What the search knew about each of the root's moves when it chose
    (mctx's search summary): visit counts, mean values (Q), the social and
    reference priors, and which moves were still allowed (not pruned)."""

    visits: np.ndarray        # (A,) int
    value: np.ndarray         # (A,) mean backed-up value, 0 where unvisited
    p_s: np.ndarray           # (A,) social prior
    p_r: np.ndarray           # (A,) reference prior
    valid: np.ndarray         # (A,) bool

    @staticmethod
    def of(visits, value, p_s, p_r, valid) -> "RootSummary":
        return RootSummary(_frozen(visits, int), _frozen(value, float), _frozen(p_s, float),
                           _frozen(p_r, float), _frozen(valid, bool))

    def moves(self, top: int = 5) -> list[dict]:
        """The moves worth logging: every visited one, and the `top` most
        likely under each prior, most visited first."""
        keep = set(np.flatnonzero(self.visits > 0).tolist())
        keep |= set(np.argsort(-self.p_s)[:top].tolist()) | set(np.argsort(-self.p_r)[:top].tolist())
        order = sorted(keep, key=lambda a: (-int(self.visits[a]), -float(self.p_r[a]), a))
        return [{"action": int(a), "visits": int(self.visits[a]),
                 "value": round(float(self.value[a]), 4), "p_s": round(float(self.p_s[a]), 4),
                 "p_r": round(float(self.p_r[a]), 4), "valid": bool(self.valid[a])}
                for a in order]


@dataclass(frozen=True)
class Decision:
    action: int
    elapsed_s: float
    simulations: int = 0
    value: float | None = None
    info: dict = field(default_factory=dict)
    root: RootSummary | None = None


class Planner(Protocol):
    name: str
    ctx: "PlanningContext"
    guarded: bool                       # flown with the 1-Hz guard between decisions (SoRTS's layer)
    decision_interval_s: float | None   # how often it decides (None: every primitive, 20 s)

    def decide(self, scene: Scene, budget_s: float | None = None) -> Decision:
        """Choose the ego's next primitive."""


def timer() -> float:
    return time.perf_counter()
