"""SoRTS, the planner: a pure library, Scene -> Decision (no sockets, sleeps
or files at decision time). Its public API is named here."""
from .base import (Decision, GuardParams, MctsParams, Planner, PlannerParams, PlanningContext, RootSummary,
                   check_scene, make_social)
from .planner import PLANNERS, make_planner
from .primitives import DEFAULT_SORTS_PARAMS, PrimitiveExecutor, PrimitiveSet
from .separation import SeparationVolume

__all__ = ["DEFAULT_SORTS_PARAMS", "Decision", "GuardParams", "MctsParams", "PLANNERS", "Planner", "PlannerParams",
           "PlanningContext", "PrimitiveExecutor", "PrimitiveSet", "RootSummary", "SeparationVolume",
           "check_scene", "make_planner", "make_social"]
