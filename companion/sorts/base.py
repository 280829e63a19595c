"""The planner's shared types: parameters, the decision and its root
summary, the planner interface and the context every planner shares.

One planner interface serves SoRTS, the ablation and any later baseline
(`companion.sorts.planner.make_planner` builds one by name). `PlanningContext`
holds what they share: the airport and pattern rules, the primitives, the
three modules (reference, social, cost map), separation rules and each
agent's reference path.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from .. import units
from ..airport import Airport, PatternRules, Runway
from ..config import ConfigError, load_toml, params_path
from ..refpath import ReferencePath
from ..types import Agent, AircraftState, Scene
from .costmap import CostMap, CostMapParams
from .primitives import DEFAULT_SORTS_PARAMS, PrimitiveSet
from .reference import ReferenceModule, ReferenceParams
from .separation import SeparationVolume
from .social import ConstantVelocityParams, ConstantVelocitySocial, SocialModule

# off the final the tree keeps this far above the stabilised-approach gate, so that the autopilot's
# capture of a level planned at the floor (and gusts) do not take the aircraft through the gate
STABILISED_FLOOR_MARGIN_M = units.ft_to_m(100)
# below the gate + this, before the threshold and within this of it, no faster than the gate allows
# (29 of the 147 go-arounds of the light-turbulence row at e395ff9, flown without the floor, were
# 'fast at 300 ft' in the funnel at 85-119 kt: too late to slow down)
SLOW_DOWN_ABOVE_GATE_M = units.ft_to_m(300)
SLOW_DOWN_WITHIN_M = 4000.0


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

    @staticmethod
    def from_section(g) -> "GuardParams":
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


@dataclass(frozen=True, kw_only=True)   # built from a file section: by name only
class SequencingParams:
    """The runway sequence kept beyond the tree's horizon (companion.autonomy.
    sequencing): a 360 on the arrival leg when the aircraft's landing slot,
    a landing gap after the one before it in the order of arrival, is at
    least half a 360 later than it would arrive."""
    enabled: bool = True
    max_orbits: int = 2              # 360s for spacing per arrival (then the tree's gap and the go-around)
    bank: float = math.radians(20)   # the 360's bank: its radius at the path's speed

    @staticmethod
    def from_section(sec) -> "SequencingParams":
        p = SequencingParams(enabled=sec.boolean("enabled", True),
                             max_orbits=sec.integer("max_orbits", 2, min=0, max=5),
                             bank=math.radians(sec.number("bank_deg", 20.0, min=5, max=30)))
        sec.done()
        return p


@dataclass(frozen=True, kw_only=True)
class DaaParams:
    """The DAA baseline's (companion.sorts.daa)."""
    period_s: float = 1.0                 # how often the bands are computed (a decision each time)
    alert_en_route_s: float = 55.0        # DO-365 corrective alerting time, en route
    alert_terminal_s: float = 45.0        # ... and in the terminal area (DAIDALUS's DTA alerter)
    ignore_below_m: float = 30.48         # intruders lower than this above the field: on the runway

    @staticmethod
    def from_section(sec) -> "DaaParams":
        p = DaaParams(period_s=sec.number("period_s", 1.0, min=0.5, max=20),
                      alert_en_route_s=sec.number("alert_en_route_s", 55.0, min=1, max=300),
                      alert_terminal_s=sec.number("alert_terminal_s", 45.0, min=1, max=300),
                      ignore_below_m=units.ft_to_m(sec.number("ignore_below_ft", 100.0, min=0)))
        sec.done()
        return p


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

    @staticmethod
    def load(path: str | Path = DEFAULT_SORTS_PARAMS) -> "PlannerParams":
        cfg = load_toml(path)
        prims = PrimitiveSet.from_section(cfg.section("primitives"))
        m = cfg.section("mcts")
        mcts = MctsParams(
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
        weights = params_path(so.string("weights", "social/pattern-v1.pt"))
        cv = ConstantVelocityParams.from_section(so)
        so.done()
        ab = cfg.section("ablation")
        lam = ab.number("lambda", required=True, min=0, max=1)
        ab.done()
        cm = CostMapParams.from_section(cfg.section("costmap"))
        guard = GuardParams.from_section(cfg.section("guard", required=False))
        daa = DaaParams.from_section(cfg.section("daa", required=False))
        sequencing = SequencingParams.from_section(cfg.section("sequencing", required=False))
        cfg.done()
        # by name: given by position, [sequencing] once landed in final_speed_cap and was ignored
        return PlannerParams(primitives=prims, mcts=mcts, separation=sep, min_height=min_height,
                             offtrack_radius=offtrack, executor_lead=lead, reference=ref, social_model=model,
                             social_weights=weights, social_cv=cv, ablation_lambda=lam, costmap=cm,
                             source=str(path), guard=guard, landing_gap_s=landing_gap, daa=daa,
                             stabilised_floor=stabilised_floor, sequencing=sequencing)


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


class PlanningContext:
    """Everything planners share, built once and reused across decisions."""

    def __init__(self, params: PlannerParams, airport: Airport, rules: PatternRules,
                 costmap: CostMap | None = None, social: SocialModule | None = None):
        self.params = params
        self.airport = airport
        self.rules = rules
        self.primitives = params.primitives
        self.reference = ReferenceModule(params.reference, self.primitives)
        self.social = social or make_social(params, airport)
        self.costmap = costmap or CostMap.build(airport, rules, params.costmap)
        self._paths: dict[str, ReferencePath] = {}
        self._progress: dict[str, int] = {}
        self._rules: dict[str, PatternRules] = {}

    def runway(self, agent: Agent) -> Runway:
        try:
            return self.airport.runway(agent.goal)
        except KeyError as exc:
            raise ValueError(f"agent {agent.id}: {exc.args[0]}") from None

    def reference_path(self, agent: Agent) -> ReferencePath:
        """The agent's reference path: set by the owner of the agent, or the
        FAA pattern from where the agent was first seen (the planner assumes
        other pilots fly the published pattern to their runway)."""
        path = self._paths.get(agent.id)
        if path is None or path.runway != agent.goal:
            path = self.airport.pattern_path(self.runway(agent), agent.state, self.rules_of(agent.id))
            self._paths[agent.id] = path
            self._progress.pop(agent.id, None)
        return path

    def rules_of(self, agent_id: str) -> PatternRules:
        """The pattern rules an agent's reference is built with: its own (an
        aircraft type that flies a wider pattern), or the shared ones."""
        return self._rules.get(agent_id, self.rules)

    def set_rules(self, agent_id: str, rules: PatternRules) -> None:
        self._rules[agent_id] = rules

    def set_reference_path(self, agent_id: str, path: ReferencePath, progress: int | None = None) -> None:
        """A path set by the agent's owner; `progress`: where along it the
        agent is now (default: found afresh at the next decision)."""
        self._paths[agent_id] = path
        if progress is None:
            self._progress.pop(agent_id, None)
        else:
            self._progress[agent_id] = progress

    def progress(self, agent: Agent, keep: bool = True) -> int:
        """Where the agent is along its reference path now, found near where
        it was last time (see ReferencePath.nearest_index). An aircraft still
        flying when its path is used up (past the threshold: it did not
        land) goes around: a new pattern is planned from where it is.
        `keep=False` only looks: the search's memory stays as it was and no
        go-around is inferred (a path missing or for another runway is still
        made, as the next decision would make it from the same state)."""
        path = self.reference_path(agent)
        k = self.reference.locate(agent.state, path, self._progress.get(agent.id))
        if not keep:
            return k
        if path.leg_at(k) == "rollout":
            self.forget(agent.id)
            path = self.reference_path(agent)
            k = self.reference.locate(agent.state, path, None)
        self._progress[agent.id] = k
        return k

    def reference_prior(self, agent: Agent, wind_en=(0.0, 0.0)):
        """The agent's primitives from its state, (A, T+1, 3) tracks and
        (A, T+1) headings, with p_r: how well each follows its reference."""
        pos, hdg = self.primitives.rollout_state(agent.state, wind_en)
        k = self.progress(agent)
        return pos, hdg, self.reference.action_distribution(self.reference_path(agent), k, pos, hdg)

    def reference_action(self, scene: Scene) -> int:
        """The primitive that best follows the ego's reference: what an
        aircraft flies when the planner cannot answer (error or deadline)."""
        check_scene(scene, self)
        p_r = self.reference_prior(scene.ego, scene.wind_en)[2]
        return int(np.argmax(np.where(self.primitives.flyable, p_r, -1.0)))

    def rejoin_circuit(self, agent: Agent) -> None:
        """After a go-around: the agent's reference is the circuit from where
        it is (upwind, crosswind past the departure end, downwind, base,
        final), as pilots fly it; a pattern entry from a climb-out still
        aligned short of the threshold would be a straight-in from far above
        the glide path."""
        self._paths[agent.id] = self.airport.circuit_path(self.runway(agent), agent.state, self.rules_of(agent.id))
        self._progress.pop(agent.id, None)

    def forget(self, agent_id: str) -> None:
        self._paths.pop(agent_id, None)
        self._progress.pop(agent_id, None)

    def floor(self) -> float:
        return self.airport.field_elevation + self.params.min_height

    def above_floor(self, pos: np.ndarray, gate: np.ndarray, runway: Runway | None = None,
                    airspeed: np.ndarray | None = None) -> np.ndarray:
        """(A,) primitives whose tracks (A, T+1, 3) stay above the floor until
        they cross the landing gate (`gate`: the sample index of the crossing,
        0 for none; Runway.gate_crossing). With a stabilised-approach gate and
        the `runway` landed on: nor below that gate plus a margin (or, already
        lower, below where they start) outside the final approach funnel; and
        given the tracks' `airspeed` (A,), none faster than the gate allows
        below the slow-down height near the final."""
        j = np.arange(pos.shape[1])[None, :]
        before_gate = (gate[:, None] == 0) | (j < gate[:, None])
        z = pos[:, :, 2]
        low = (z < self.floor()) & before_gate
        p = self.params
        if p.stabilised_height > 0 and runway is not None:
            elev = self.airport.field_elevation
            gate_z = np.minimum(elev + p.stabilised_height + STABILISED_FLOOR_MARGIN_M, z[:, :1])
            step = np.diff(pos[:, :, :2], axis=1)
            track = np.arctan2(step[..., 0], step[..., 1])      # the ground track into each sample
            final = runway.in_final_funnel(pos[:, 1:, 0], pos[:, 1:, 1], track)
            low[:, 1:] |= (z[:, 1:] < gate_z - 1e-6) & ~final & before_gate[:, 1:]
            if airspeed is not None and p.final_speed_cap > 0:
                u, v = runway.to_runway(pos[:, 1:, 0], pos[:, 1:, 1])
                near = (u < 0.0) & (u > -SLOW_DOWN_WITHIN_M) & (np.abs(v) < SLOW_DOWN_WITHIN_M)
                slow_down = near & (z[:, 1:] < elev + p.stabilised_height + SLOW_DOWN_ABOVE_GATE_M)
                fast = np.asarray(airspeed) > p.final_speed_cap + 1e-6
                low[:, 1:] |= slow_down & fast[:, None] & before_gate[:, 1:]
        return ~low[:, 1:].any(axis=1)


def check_scene(scene: Scene, ctx: PlanningContext) -> None:
    """Refuse scenes the planner cannot plan from, with a clear reason."""
    if not isinstance(scene, Scene):
        raise TypeError(f"expected a Scene, got {type(scene).__name__}")
    for agent in scene.agents:
        ctx.runway(agent)
        if agent.state.airspeed <= 0:
            raise ValueError(f"agent {agent.id}: airspeed must be positive, got {agent.state.airspeed}")


def end_state(prims: PrimitiveSet, action: int, start: AircraftState,
              pos: np.ndarray, hdg: np.ndarray) -> AircraftState:
    """State at the end of an already rolled-out primitive (pos (T+1,3))."""
    return AircraftState(start.t + prims.duration, float(pos[-1, 0]), float(pos[-1, 1]),
                         float(pos[-1, 2]), float(hdg[-1] % (2 * math.pi)),
                         float(prims.airspeed[action]), float(prims.climb_rate[action]),
                         float(prims.turn_rate[action]))


def make_social(params: PlannerParams, airport: Airport, model: str | None = None) -> SocialModule:
    """The social module the parameters ask for (`model` overrides them)."""
    model = model or params.social_model
    if model == "cv":
        return ConstantVelocitySocial(params.social_cv, params.primitives)
    if model == "learned":
        from .social_model import LearnedSocial
        return LearnedSocial(params.social_weights, airport, params.primitives)
    raise ConfigError(f"unknown social model {model!r}; choose 'learned' or 'cv'")


def timer() -> float:
    return time.perf_counter()
