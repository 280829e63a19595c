"""Planners by name: the one factory behind `--planner` and the app's config."""
from __future__ import annotations

from ..config import ConfigError
from .ablation import AblationPlanner
from .base import Planner
from .context import PlanningContext
from .daa import DaaPlanner
from .mcts import SortsPlanner

PLANNERS = {"sorts": SortsPlanner, "ablation": AblationPlanner, "daa": DaaPlanner}


def make_planner(name: str, ctx: PlanningContext) -> Planner:
    if name not in PLANNERS:
        raise ConfigError(f"unknown planner {name!r}; choose one of {sorted(PLANNERS)}")
    return PLANNERS[name](ctx)
