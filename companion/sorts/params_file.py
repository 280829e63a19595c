"""Reading the planner's parameters from a TOML file (params/sorts.toml):
each section into its frozen record (companion.sorts.params), every key
checked, an error naming the file, the key and what was expected."""
from __future__ import annotations

import math
from pathlib import Path

from .. import units
from ..config import Section, load_toml, resolve
from .costmap import CostMapParams
from .params import DaaParams, GuardParams, MctsParams, PlannerParams, SequencingParams
from .primitives import DEFAULT_SORTS_PARAMS, PrimitiveSet
from .reference import ReferenceParams
from ..rules.separation import SeparationVolume
from .social import ConstantVelocityParams


def load_planner_params(path: str | Path = DEFAULT_SORTS_PARAMS) -> PlannerParams:
    """The planner's parameters from a file (default: the shipped one)."""
    cfg = load_toml(path)
    prims = PrimitiveSet.from_section(cfg.section("primitives"))
    mcts = mcts_params(cfg.section("mcts"))
    s = cfg.section("separation")
    vertical_ft = s.number("vertical_ft", 0.0, min=0)
    sep = SeparationVolume("planner", s.number("horizontal_m", required=True, min=1),
                           units.ft_to_m(vertical_ft) if vertical_ft > 0 else math.inf)
    s.done()
    p = cfg.section("planner")
    min_height = units.ft_to_m(p.number("min_height_ft_agl", 100.0, min=0))
    offtrack = p.number("offtrack_radius_m", 12000.0, min=1000)
    lead = p.number("executor_lead_s", 5.0, min=0.5)
    landing_gap = p.number("landing_gap_s", 30.0, min=0, max=300)
    stabilised_floor = p.boolean("stabilised_floor", False)
    p.done()
    ref = ReferenceParams.from_section(cfg.section("reference"))
    so = cfg.section("social")
    model = so.string("model", "learned", choices=("learned", "cv"))
    weights = resolve(path, so.string("weights", "social/runway-v2.npz"))   # beside the file, or in params/
    cv = ConstantVelocityParams.from_section(so)
    so.done()
    ab = cfg.section("ablation")
    lam = ab.number("lambda", required=True, min=0, max=1)
    ab.done()
    cm = CostMapParams.from_section(cfg.section("costmap"))
    guard = guard_params(cfg.section("guard", required=False))
    daa = daa_params(cfg.section("daa", required=False))
    sequencing = sequencing_params(cfg.section("sequencing", required=False))
    cfg.done()
    # by name: given by position, [sequencing] once landed in final_speed_cap and was ignored
    return PlannerParams(primitives=prims, mcts=mcts, separation=sep, min_height=min_height,
                         offtrack_radius=offtrack, executor_lead=lead, reference=ref, social_model=model,
                         social_weights=weights, social_cv=cv, ablation_lambda=lam, costmap=cm,
                         source=str(path), guard=guard, landing_gap_s=landing_gap, daa=daa,
                         stabilised_floor=stabilised_floor, sequencing=sequencing)


def mcts_params(m: Section) -> MctsParams:
    out = MctsParams(
        simulations=m.integer("simulations", required=True, min=1),
        c1=m.number("c1", required=True, min=0),
        c2=m.number("c2", required=True, min=0),
        max_depth=m.integer("max_depth", required=True, min=1, max=200),
        time_budget=m.number("time_budget_s", 0.0, min=0),
        conflict_distance=m.number("conflict_distance_m", 3000.0, min=0),
        tcpa_horizon=m.number("tcpa_horizon_s", 300.0, min=1),
        likely_actions=m.integer("likely_actions", 5, min=0, max=252),
        likely_by_family=m.string("likely_by", "family", choices=("primitive", "family")) == "family",
        robust_first_move=m.boolean("robust_first_move", False),
        likely_every_depth=m.boolean("likely_every_depth", False),
        background_check=m.boolean("background_check", True),
    )
    m.done()
    return out


def guard_params(g: Section) -> GuardParams:
    out = GuardParams(
        enabled=g.boolean("enabled", True),
        horizon_s=g.number("horizon_s", 40.0, min=5, max=120),
        act_within_s=g.number("act_within_s", 25.0, min=0, max=120),
        escape_within_s=g.number("escape_within_s", 15.0, min=0, max=120),
        escalate_within_s=g.number("escalate_within_s", 0.0, min=0, max=120),
        own_deviation_m=g.number("own_deviation_m", 150.0, min=10),
        replan_interval_s=g.number("replan_interval_s", 10.0, min=1, max=60),
        ignore_below_m=units.ft_to_m(g.number("ignore_below_ft", 100.0, min=0)))
    if max(out.act_within_s, out.escape_within_s, out.escalate_within_s) > out.horizon_s:
        raise g.error("act_within_s", "act_within_s, escape_within_s and escalate_within_s must not "
                                      "exceed horizon_s")
    g.done()
    return out


def sequencing_params(sec: Section) -> SequencingParams:
    p = SequencingParams(enabled=sec.boolean("enabled", True),
                         max_orbits=sec.integer("max_orbits", 2, min=0, max=5),
                         bank=math.radians(sec.number("bank_deg", 20.0, min=5, max=30)))
    sec.done()
    return p


def daa_params(sec: Section) -> DaaParams:
    p = DaaParams(period_s=sec.number("period_s", 1.0, min=0.5, max=20),
                  alert_en_route_s=sec.number("alert_en_route_s", 55.0, min=1, max=300),
                  alert_terminal_s=sec.number("alert_terminal_s", 45.0, min=1, max=300),
                  ignore_below_m=units.ft_to_m(sec.number("ignore_below_ft", 100.0, min=0)))
    sec.done()
    return p
