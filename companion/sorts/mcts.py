"""SoRTS: Monte Carlo Tree Search biased by the social, reference and cost-map
modules (paper Eq. 3-7).

Selection maximises U = Q + c1*P_S + c2*P_R with
    P_S(s,a) = sqrt(N(s)) / (N(s,a) + 1) * p_s(s,a)                (Eq. 7)
    Q, P_R running means of the backed-up value and reference term (Eq. 5, 6)
An unexpanded node is a leaf: its value is the cost map (no rollout); the
goal is +1 and an unavoidable loss of separation -1. Actions that lose
separation are pruned.

Shared clock (the reference code moves one agent per step and compares
unsynchronised segments, sorts.md §11): a tree level is one 20-s step of
the joint state. The ego picks its primitive at an ego node; the partner
(the most conflicting other aircraft, see `choose_partner`) then picks its
own at a partner node, knowing the ego's; both are flown over the same 20 s
and checked against each other at equal times. All other agents are
advanced by the social module's most likely primitive in one joint rollout
shared by the whole tree. With one agent in the sky, only the ego moves.

Beyond the paper, for safety when every aircraft runs this planner: the ego
also keeps clear of the partner's likely primitives at every ego node, and
of every background aircraft's on the first step (`search.allowed`); an edge into a
node with no safe move is pruned when alternatives remain; a landing counts
(+1) only if the partner still has a safe move; the partner keeps clear of
the background only where it can (their conflict is not the ego's loss); and
when every searched move loses separation the ego flies the least bad one.
Optionally (`robust_first_move`) the first move keeps clear of every move of
every other aircraft, where such moves exist.
"""
from __future__ import annotations

import numpy as np

from ..types import Scene
from . import masks
from .background import Background, same_strip
from .base import Decision, RootSummary, timer
from .context import PlanningContext, check_scene
from .search import NEG, Search, run, select
from ..rules.separation import min_horizontal_distance, time_to_closest_approach
from .tree import EGO, Node

LEAST_BAD_HEIGHT_TOLERANCE_M = 5.0   # nothing above the floor: primitives this near the highest are as good


class SortsPlanner:
    name = "sorts"
    guarded = True                 # flown with the guard between decisions
    decision_interval_s = None     # decides once a primitive (20 s)

    def __init__(self, ctx: PlanningContext):
        self.ctx = ctx
        self.params = ctx.params.mcts

    def decide(self, scene: Scene, budget_s: float | None = None) -> Decision:
        t0 = timer()
        check_scene(scene, self.ctx)
        budget = self.params.time_budget if budget_s is None else budget_s
        search, progress = self._search(scene)
        partner = search.partner
        states = (scene.ego.state, partner.state if partner else None)
        tracks = (scene.ego.history, partner.history if partner else None)
        root = Node(0, EGO, states, tracks, (None, None), partner is not None, progress=progress)
        sims = run(search, root, budget, t0)
        action, value = self._choose(search, root)
        info = {"partner": partner.id if partner else None,
                "background": [scene.agents[i].id for i in search.background.indices],
                "valid_actions": int(root.valid.sum()),
                "visits": int(root.edge_visits.max()) if sims else 0}
        root_summary = RootSummary.of(root.edge_visits, root.q, root.p_s, root.p_r, root.valid)
        return Decision(action, timer() - t0, sims, value, info, root_summary)

    def _search(self, scene: Scene) -> tuple[Search, tuple]:
        """This decision's state (the partner chosen, the rest in the
        background) and where the pair are along their reference paths."""
        ctx = self.ctx
        partner_idx = self.choose_partner(scene)
        others = [i for i in range(1, len(scene.agents)) if i != partner_idx]
        partner = scene.agents[partner_idx] if partner_idx is not None else None
        ego_runway = ctx.runway(scene.ego)
        partner_runway = ctx.runway(partner) if partner else None
        background = Background(ctx, scene, others)
        # progress first: an aircraft past the end of its path gets a new one, the one searched
        progress = (ctx.progress(scene.ego), ctx.progress(partner) if partner else None)
        return Search(ctx, scene, partner,
                      runways=(ego_runway, partner_runway),
                      paths=(ctx.reference_path(scene.ego), ctx.reference_path(partner) if partner else None),
                      background=background,
                      partner_strip=partner is not None and same_strip(partner_runway, ego_runway),
                      runway_index=ctx.airport.runway_index(scene.ego.goal)), progress

    def choose_partner(self, scene: Scene) -> int | None:
        """Index (in scene.agents) of the other agent to plan jointly with.

        First any aircraft already within twice the separation radius (one in
        trail on the downwind keeps its distance: its TCPA is 0), nearest
        first; then the soonest closest approach among aircraft converging to
        pass within the conflict distance inside the horizon (the reference
        code takes the smallest TCPA, which any diverging aircraft wins at 0);
        failing both, the nearest one."""
        if not any(a.airborne for a in scene.agents[1:]):
            return None
        ego = scene.ego.state
        ve = ego.ground_velocity(scene.wind_en)
        best, best_key = None, None
        for i, agent in enumerate(scene.agents[1:], start=1):
            if not agent.airborne:          # on the runway: background, not a player
                continue
            t, d = time_to_closest_approach(ego.position, ve, agent.state.position,
                                            agent.state.ground_velocity(scene.wind_en))
            now = float(np.hypot(agent.state.east - ego.east, agent.state.north - ego.north))
            conflict = 0 < t <= self.params.tcpa_horizon and d < self.params.conflict_distance
            if now < 2 * self.ctx.params.separation.horizontal:
                key = (0, now, t)
            elif conflict:
                key = (1, t, d)
            else:
                key = (2, now, t)
            if best_key is None or key < best_key:
                best, best_key = i, key
        return best

    def _choose(self, search: Search, root: Node) -> tuple[int, float | None]:
        if root.terminal is not None or not root.valid.any():
            # no action keeps separation: take the one that keeps the most
            return self._least_bad(search, root), -1.0
        if root.edge_visits.sum() == 0:
            a = select(root, self.params)
            return a, None
        if not (root.valid & (root.edge_visits > 0) & (root.q > -1.0 + 1e-9)).any():
            # every move searched lost separation further on (and those were
            # pruned): an unsearched one is no better a guess than any other,
            # so take the one that keeps the most
            return self._least_bad(search, root), -1.0
        key = np.where(root.valid, root.edge_visits + 1e-6 * (root.q - root.q.min()), NEG)
        a = int(np.argmax(key))
        return a, float(root.q[a])

    def _least_bad(self, search: Search, root: Node) -> int:
        """No primitive keeps separation: among the flyable ones (if none is,
        those whose lowest point is highest), the one whose closest approach
        to anyone is largest (capped, so that ties fall to the reference),
        ties to the best p_r."""
        pos = root.pos
        closest = np.full(len(pos), 5000.0)
        bg = search.background.tracks(0)
        if bg is not None:
            closest = np.minimum(closest, min_horizontal_distance(pos[:, None], bg[None]).min(axis=1))
        if search.partner is not None:
            guess = self.ctx.primitives.rollout_motion(search.partner.state, search.scene.wind_en)
            closest = np.minimum(closest, min_horizontal_distance(pos, guess[None]))
        flyable = masks.flyable(self.ctx, pos, root.gate, runway=search.runways[EGO])
        if not flyable.any():
            # nothing stays above the floor (already low, off the final) or in the planning area:
            # height first. Ranked by separation and the reference alone, a 30-degree turn down
            # toward the runway at 80 ft AGL 1.9 km out flew into the ground (seed 21, 3 agents,
            # MAVLink world, episode 12)
            can = masks.flyable(self.ctx, pos, root.gate, floor=False)
            lowest = np.where(can if can.any() else True, pos[:, 1:, 2].min(axis=1), -np.inf)
            flyable = lowest >= lowest.max() - LEAST_BAD_HEIGHT_TOLERANCE_M
        score = np.where(flyable, closest + root.p_r, -np.inf)
        return int(np.argmax(score))
