"""The planner's parameters: frozen records, no I/O (read from a file by
`companion.sorts.params_file`). One `PlannerParams` carries everything a
planner is built with: the primitives, the search's constants, separation,
the three modules' settings and the layers around the search (guard,
sequencing, the DAA baseline's)."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from .costmap import CostMapParams
from .primitives import PrimitiveSet
from .reference import ReferenceParams
from ..rules.separation import SeparationVolume
from .social import ConstantVelocityParams


@dataclass(frozen=True)
class MctsParams:
    simulations: int
    c1: float
    c2: float
    max_depth: int
    time_budget: float
    conflict_distance: float
    tcpa_horizon: float
    likely_actions: int
    likely_by_family: bool = True    # rank other aircraft's likely moves by turn family, not primitive
    robust_first_move: bool = False  # first move clear of every move of the others, when one is
    likely_every_depth: bool = False  # the ego clear of the background's likely moves at every depth
    background_check: bool = True     # the tree keeps clear of the aircraft outside the playing pair


@dataclass(frozen=True)
class GuardParams:
    """The 1-Hz conformance and conflict monitor between decisions
    (companion.autonomy.guard); it keeps clear of the planner's volume."""
    enabled: bool = True
    horizon_s: float = 40.0          # how far ahead the conflict probe looks
    act_within_s: float = 25.0       # a loss predicted this soon re-plans, foreseen or not
    escape_within_s: float = 15.0    # the new plan still loses separation this soon: escape
    escalate_within_s: float = 0.0   # a second re-plan for the same neighbour still losing it this soon: escape (0: off)
    own_deviation_m: float = 150.0   # the ownship this far off its primitive's track: off the plan
    replan_interval_s: float = 10.0  # vehicle s between event-triggered decisions, at least
    ignore_below_m: float = 30.48    # neighbours lower than this above the field: on the runway


@dataclass(frozen=True, kw_only=True)   # built from a file section: by name only
class SequencingParams:
    """The runway sequence kept beyond the tree's horizon (companion.autonomy.
    sequencing): a 360 on the arrival leg when the aircraft's landing slot,
    a landing gap after the one before it in the order of arrival, is at
    least half a 360 later than it would arrive."""
    enabled: bool = True
    max_orbits: int = 2              # 360s for spacing per arrival (then the tree's gap and the go-around)
    bank: float = math.radians(20)   # the 360's bank: its radius at the path's speed


@dataclass(frozen=True, kw_only=True)
class DaaParams:
    """The DAA baseline's (companion.sorts.daa)."""
    period_s: float = 1.0                 # how often the bands are computed (a decision each time)
    alert_en_route_s: float = 55.0        # DO-365 corrective alerting time, en route
    alert_terminal_s: float = 45.0        # ... and in the terminal area (DAIDALUS's DTA alerter)
    ignore_below_m: float = 30.48         # intruders lower than this above the field: on the runway


@dataclass(frozen=True)
class PlannerParams:
    primitives: PrimitiveSet
    mcts: MctsParams
    separation: SeparationVolume
    min_height: float            # m AGL
    offtrack_radius: float       # m
    executor_lead: float         # s
    reference: ReferenceParams
    social_model: str                 # "learned" | "cv"
    social_weights: Path              # weights of the learned model
    social_cv: ConstantVelocityParams
    ablation_lambda: float
    costmap: CostMapParams
    source: str
    guard: GuardParams = GuardParams()
    landing_gap_s: float = 30.0  # no landing sooner than this after another aircraft crossed the threshold
    daa: DaaParams = DaaParams()  # the DAA baseline's (companion.sorts.daa)
    stabilised_floor: bool = False   # with a type's approach: nothing below its stabilised-approach gate off the final
    stabilised_height: float = 0.0   # m AGL: that gate (set by for_aircraft; 0: no such floor)
    final_speed_cap: float = 0.0     # m/s: with that gate, nothing faster low near the final (0: no cap)
    sequencing: SequencingParams = SequencingParams()   # with real landings: 360s to keep the runway sequence

    def for_aircraft(self, performance, approach=None) -> "PlannerParams":
        """The same planner for a type: its primitives those it can fly, its
        rollouts with its response, and no landing closer behind another
        than the type's runway needs (companion.aircraft.Performance). A
        landing gap switched off (0) stays off. Given the type's approach
        (companion.aircraft.ApproachProfile) and `stabilised_floor`, the tree
        does not descend below the stabilised-approach gate off the final,
        where the aircraft would have to go around, nor low near the final
        faster than the gate allows."""
        gap = self.landing_gap_s
        if gap > 0:
            gap = max(gap, performance.landing_spacing_s)
        floor = approach is not None and self.stabilised_floor
        return replace(self, primitives=self.primitives.for_aircraft(performance), landing_gap_s=gap,
                       stabilised_height=approach.stabilised_height if floor else 0.0,
                       final_speed_cap=approach.final_speed_cap if floor else 0.0)
