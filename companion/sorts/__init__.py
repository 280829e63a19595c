"""SoRTS, the planner: a pure library, Scene -> Decision (no sockets, sleeps
or files at decision time). Its public API is named here, and nothing
outside this package imports past it (a lint rule keeps it so).

    params, params_file   the frozen parameters, and reading them from TOML
    base                  the decision, its root summary, the planner protocol
    context               what planners share: modules, paths, the floor
    mcts                  SoRTS: the partner, the search's start and its choice
    search, tree, masks   the search (simulate/expand/backward/select), its nodes, its pruning
    background            the aircraft outside the playing pair
    primitives, reference, social, costmap, features   the parts
    ablation, daa, planner   the baselines and the planners by name
"""
from .base import Decision, Planner, RootSummary
from .context import PlanningContext, check_scene, make_social
from .costmap import CostMap, CostMapError, CostMapParams
from .features import (EXIT_SECTORS, FIXED_AIRPORT, RUNWAY_FRAME, FeatureLayout, air_heading, ego_to_local,
                       future_to_ego, goal_index, mirror_rows, pattern_sides, primitive_errors)
from .features import encode as encode_features
from .params import DaaParams, GuardParams, MctsParams, PlannerParams, SequencingParams
from .params_file import load_planner_params
from .planner import PLANNERS, make_planner
from .primitives import DEFAULT_SORTS_PARAMS, PrimitiveExecutor, PrimitiveSet
from .social import ConstantVelocityParams, ConstantVelocitySocial, SocialModelError, SocialModule

from .social_model import LearnedSocial, SocialForward, agent_track
from .social_weights import read_weights, write_weights

# the network in torch, for training and evaluating it: imported when first asked for,
# so that flying (numpy alone) and a --help never load torch
_WITH_TORCH = {"SocialNet", "load_weights", "save_weights"}


def __getattr__(name: str):
    if name in _WITH_TORCH:
        from . import social_net
        return getattr(social_net, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    # planning
    "DEFAULT_SORTS_PARAMS", "Decision", "PLANNERS", "Planner", "PlanningContext", "RootSummary", "check_scene",
    "make_planner", "make_social",
    # parameters
    "DaaParams", "GuardParams", "MctsParams", "PlannerParams", "SequencingParams", "load_planner_params",
    # the parts
    "CostMap", "CostMapError", "CostMapParams", "PrimitiveExecutor", "PrimitiveSet",
    # the social module, its features (for training it: companion.social_training)
    "ConstantVelocityParams", "ConstantVelocitySocial", "EXIT_SECTORS", "FIXED_AIRPORT", "FeatureLayout",
    "LearnedSocial", "RUNWAY_FRAME", "mirror_rows", "pattern_sides",
    "SocialForward", "SocialModelError", "SocialModule", "SocialNet", "agent_track", "air_heading", "ego_to_local",
    "encode_features", "future_to_ego", "goal_index", "load_weights", "primitive_errors", "read_weights",
    "save_weights", "write_weights",
]
