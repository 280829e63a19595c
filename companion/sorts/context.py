"""What every planner shares, built once and reused across decisions: the
airport and pattern rules, the primitives, the three modules (reference,
social, cost map), separation rules and each agent's reference path (and
where along it the agent is)."""
from __future__ import annotations

import math

import numpy as np

from .. import units
from ..airspace.airport import Airport, PatternRules, Runway
from ..config import ConfigError
from ..airspace.refpath import ReferencePath
from ..types import Agent, AircraftState, Scene
from .costmap import CostMap
from .params import PlannerParams
from .primitives import PrimitiveSet
from .reference import ReferenceModule
from .social import ConstantVelocitySocial, SocialModule
from .social_model import LearnedSocial

# off the final the tree keeps this far above the stabilised-approach gate, so that the autopilot's
# capture of a level planned at the floor (and gusts) do not take the aircraft through the gate
STABILISED_FLOOR_MARGIN_M = units.ft_to_m(100)
# below the gate + this, before the threshold and within this of it, no faster than the gate allows
# (29 of the 147 go-arounds of the light-turbulence row at e395ff9, flown without the floor, were
# 'fast at 300 ft' in the funnel at 85-119 kt: too late to slow down)
SLOW_DOWN_ABOVE_GATE_M = units.ft_to_m(300)
SLOW_DOWN_WITHIN_M = 4000.0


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
        return LearnedSocial(params.social_weights, airport, params.primitives)
    raise ConfigError(f"unknown social model {model!r}; choose 'learned' or 'cv'")
