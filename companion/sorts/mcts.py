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
of every background aircraft's on the first step (`_valid`); an edge into a
node with no safe move is pruned when alternatives remain; a landing counts
(+1) only if the partner still has a safe move; the partner keeps clear of
the background only where it can (their conflict is not the ego's loss); and
when every searched move loses separation the ego flies the least bad one.
Optionally (`robust_first_move`) the first move keeps clear of every move of
every other aircraft, where such moves exist.
"""
from __future__ import annotations

import math

import numpy as np

from ..types import Agent, AircraftState, Scene
from ..units import G
from .base import Decision, PlanningContext, RootSummary, check_scene, end_state, timer
from .separation import excursion, min_horizontal_distance, time_to_closest_approach, violates

EGO, PARTNER = 0, 1
_NEG = -np.inf
LEAST_BAD_HEIGHT_TOLERANCE_M = 5.0   # nothing above the floor: primitives this near the highest are as good


def same_strip(a, b) -> bool:
    """Two landing directions of one strip of concrete (or the same one)."""
    if a.ident == b.ident:
        return True
    far = a.threshold + a.along * a.length
    return bool(np.hypot(*(far - b.threshold)) < 150.0)


class _Node:
    __slots__ = ("depth", "mover", "states", "tracks", "headings", "partner_active", "pending",
                 "pending_track", "pending_heading", "terminal", "expanded", "pos", "hdg",
                 "valid", "p_s", "p_r", "n_s", "n_sa", "q", "pr", "children", "value",
                 "partner_move", "gate", "progress", "busy")

    def __init__(self, depth, mover, states, tracks, headings, partner_active,
                 pending=None, pending_track=None, pending_heading=None, terminal=None):
        self.depth = depth
        self.mover = mover
        self.states = states              # (ego, partner-or-None) AircraftState at node time
        self.tracks = tracks              # last track (T+1, 3) per playing agent
        self.headings = headings          # matching headings (T+1,)
        self.partner_active = partner_active
        self.pending = pending            # ego action awaiting the partner (partner nodes)
        self.pending_track = pending_track
        self.pending_heading = pending_heading
        self.terminal = terminal
        self.expanded = False
        self.children = {}
        self.n_s = 0
        self.partner_move = None          # partner's (pos, hdg, p_s, p_r) at this state
        self.progress = None              # (ego, partner) index along their reference paths
        self.busy = ()                    # times the partner crossed the ego's strip's threshold, this branch


class _Background:
    """Agents outside the playing pair, advanced by the social module's most
    likely primitive in one joint rollout (computed lazily, per depth)."""

    def __init__(self, ctx: PlanningContext, scene: Scene, indices: list[int]):
        self.ctx = ctx
        self.indices = indices
        self.scene = scene
        self._states = [list(scene.agents)]     # agents at each depth
        self._tracks: list[np.ndarray] = []     # (n, T+1, 3) most likely tracks per depth
        self._likely: list[np.ndarray | None] = []   # per depth: (n * k, T+1, 3) likely tracks
        self._hint: dict[int, int] = {}              # each one's progress along its path, last depth
        self._first_moves: list[np.ndarray] = []   # depth 0: all primitives of each airborne one
        self._horizontal_only = math.isinf(ctx.params.separation.vertical)
        self._landed: set[int] = set()
        self.crossings: list[float] = []        # when background aircraft cross the ego's strip's threshold
        rw = ctx.runway(scene.ego)
        # on the ego's runway now (rolling out): it occupies it; anywhere the
        # gate lets a landing cross counts, and a little beyond (a kinematic
        # landing rolls out where it crossed, up to the gate's half-width off
        # the centreline, and drifts with the wind as it rolls)
        lateral = ctx.rules.gate.max_lateral + 3 * rw.width
        for a in scene.others:
            if not a.airborne and rw.holds(a.state.east, a.state.north, lateral):
                self.crossings.append(scene.time)

    def tracks(self, depth: int) -> np.ndarray | None:
        if not self.indices:
            return None
        prims = self.ctx.primitives
        k = self.ctx.params.mcts.likely_actions
        while len(self._tracks) <= depth:
            agents = self._states[-1]
            scene = Scene(self.scene.time + prims.duration * len(self._tracks), agents[0],
                          tuple(agents[1:]), self.scene.wind_en)
            rolls = [tuple(x[None] for x in prims.rollout_state(a.state, scene.wind_en))
                     for a in (agents[i] for i in self.indices)]
            p = self.ctx.social.action_distributions(scene, self.indices,
                                                     np.stack([r[0][0] for r in rolls]))
            nxt, tr, likely = list(agents), [], []
            for row, i in enumerate(self.indices):
                gone = i in self._landed           # landed at an earlier depth
                a = int(np.argmax(np.where(prims.flyable, p[row], -1.0)))   # what it can fly
                s = agents[i].state
                pos, hdg = rolls[row]
                nxt[i] = Agent(agents[i].id, end_state(prims, a, s, pos[0, a], hdg[0, a]),
                               agents[i].goal, pos[0, a])
                track = pos[0, a]
                if i in self._landed:      # on the runway: no longer traffic
                    track = np.full_like(track, 1e9)
                else:
                    j = int(self.ctx.runway(agents[i]).gate_crossing(
                        track[None], self.ctx.rules.gate, self.ctx.airport.field_elevation)[0])
                    if j:
                        self._landed.add(i)
                        if self.strip(agents[i]):
                            self.crossings.append(s.t + float(prims.times[j - 1]))
                tr.append(track)
                if agents[i].airborne and not gone:   # what it will most likely fly next
                    if not self._tracks:
                        self._first_moves.append(pos[0])
                    if not self._tracks or self.ctx.params.mcts.likely_every_depth:
                        path = self.ctx.reference_path(agents[i])
                        if not self._tracks:
                            k_i = self.ctx.progress(agents[i])
                        else:        # further on: found near the last, the context's own left alone
                            k_i = self.ctx.reference.locate(s, path, self._hint.get(i))
                        self._hint[i] = k_i
                        p_r = self.ctx.reference.action_distribution(path, k_i, pos[0], hdg[0])
                        likely.append(pos[0, _likely(prims, p[row], p_r, k, self._horizontal_only, s,
                                                     self.ctx.params.mcts.likely_by_family)])
                elif not self._tracks:     # rolling out: no pattern to follow
                    likely.append(pos[0, _likely(prims, p[row], p[row], k, self._horizontal_only, s,
                                                 self.ctx.params.mcts.likely_by_family)])
            self._likely.append(np.concatenate(likely) if likely else None)
            self._states.append(nxt)
            self._tracks.append(np.stack(tr))
        return self._tracks[depth]

    def strip(self, agent: Agent) -> bool:
        """Lands on the ego's strip (either direction)."""
        return same_strip(self.ctx.runway(agent), self.ctx.runway(self.scene.ego))

    def likely_at(self, depth: int) -> np.ndarray | None:
        """The most likely primitives of every background agent at a depth
        (from where its likeliest moves put it): its social module's top few
        and its best pattern-following ones. Beyond the first level only with
        `likely_every_depth`."""
        if self.tracks(depth) is None:
            return None
        return self._likely[depth]

    def every_now(self) -> np.ndarray | None:
        """Every move of every airborne background agent for the next step
        (one per turn family when separation is horizontal only)."""
        self.tracks(0)
        if not self._first_moves:
            return None
        pick = _every_move(self.ctx.primitives, self._horizontal_only)
        return np.concatenate([pos[pick] for pos in self._first_moves])

    def agents_at(self, depth: int) -> list[Agent]:
        self.tracks(depth)
        return [self._states[depth][i] for i in self.indices] if self.indices else []


class SortsPlanner:
    name = "sorts"
    guarded = True                 # flown with the guard between decisions
    decision_interval_s = None     # decides once a primitive (20 s)

    def __init__(self, ctx: PlanningContext):
        self.ctx = ctx
        self.params = ctx.params.mcts
        self._horizontal_only = math.isinf(ctx.params.separation.vertical)
        self._reach_of = (None, None)       # (rollout, its excursion): computed once per node

    # -- public -------------------------------------------------------------------
    def decide(self, scene: Scene, budget_s: float | None = None) -> Decision:
        t0 = timer()
        check_scene(scene, self.ctx)
        budget = self.params.time_budget if budget_s is None else budget_s
        self._scene = scene
        self._ego = scene.ego
        self._runway_index = self.ctx.airport.runway_index(scene.ego.goal)
        partner_idx = self.choose_partner(scene)
        others = [i for i in range(1, len(scene.agents)) if i != partner_idx]
        self._partner = scene.agents[partner_idx] if partner_idx is not None else None
        self._runways = [self.ctx.runway(scene.ego),
                         self.ctx.runway(self._partner) if self._partner else None]
        self._background = _Background(self.ctx, scene, others)
        self._partner_strip = self._partner is not None and self._background.strip(self._partner)
        progress = (self.ctx.progress(scene.ego),
                    self.ctx.progress(self._partner) if self._partner else None)
        self._paths = [self.ctx.reference_path(scene.ego),
                       self.ctx.reference_path(self._partner) if self._partner else None]

        states = (scene.ego.state, self._partner.state if self._partner else None)
        tracks = (scene.ego.history, self._partner.history if self._partner else None)
        root = _Node(0, EGO, states, tracks, (None, None), self._partner is not None)
        root.progress = progress
        sims, slowest = 0, 0.0
        self._expand(root)
        while root.terminal is None and sims < self.params.simulations:
            now = timer()
            if budget > 0 and (now - t0) + slowest > budget:
                break
            self._simulate(root)
            slowest = max(slowest, timer() - now)
            sims += 1
        action, value = self._choose(root)
        info = {"partner": self._partner.id if self._partner else None,
                "background": [scene.agents[i].id for i in others],
                "valid_actions": int(root.valid.sum()),
                "visits": int(root.n_sa.max()) if sims else 0}
        root_summary = RootSummary.of(root.n_sa, root.q, root.p_s, root.p_r, root.valid)
        return Decision(action, timer() - t0, sims, value, info, root_summary)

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

    # -- tree ---------------------------------------------------------------------
    def _simulate(self, root: _Node) -> None:
        node, path = root, []
        while True:
            if node.terminal is not None:
                value = node.terminal
                break
            if not node.expanded:
                value = self._expand(node)
                if node.terminal is not None:
                    value = node.terminal
                break
            a = self._select(node)
            path.append((node, a))
            child = node.children.get(a)
            if child is None:
                child = self._child(node, a)
                node.children[a] = child
            if not child.expanded and child.terminal is None:
                value = self._expand(child)
                if child.terminal is not None:
                    value = child.terminal
                    if value < 0 and node.valid.sum() > 1:
                        node.valid[a] = False     # no safe move follows: prune the edge
                break
            node = child
        # reference term backed up to each edge: mean p_r of the path below it (Eq. 6)
        h = np.array([n.p_r[a] for n, a in path])
        suffix = np.cumsum(h[::-1])[::-1] / np.arange(len(h), 0, -1) if len(h) else h
        for (n, a), hr in zip(path, suffix, strict=True):
            k = n.n_sa[a]
            n.q[a] = (k * n.q[a] + value) / (k + 1)
            n.pr[a] = (k * n.pr[a] + hr) / (k + 1)
            n.n_sa[a] = k + 1
            n.n_s += 1

    def _select(self, node: _Node) -> int:
        p = self.params
        u = node.q + p.c1 * math.sqrt(node.n_s) / (node.n_sa + 1.0) * node.p_s + p.c2 * node.pr
        return int(np.argmax(np.where(node.valid, u, _NEG)))

    def _expand(self, node: _Node) -> float:
        ctx, prims = self.ctx, self.ctx.primitives
        if node.mover == PARTNER:
            # the partner's options were rolled out at the ego node above
            pos, hdg, node.p_s, node.p_r = node.partner_move
        else:
            s: AircraftState = node.states[EGO]
            if node.depth > 0:     # progress along the paths, searched from the parent's
                hint = node.progress
                node.progress = (
                    ctx.reference.locate(s, self._paths[EGO], hint[EGO]),
                    ctx.reference.locate(node.states[PARTNER], self._paths[PARTNER], hint[PARTNER])
                    if node.partner_active else None)
            pos, hdg = self._rollout(s)
            scene = self._node_scene(node)
            if node.partner_active:       # one social call for both players
                p_pos, p_hdg = self._rollout(node.states[PARTNER])
                p = ctx.social.action_distributions(scene, [0, 1], np.stack([pos, p_pos]))
                node.partner_move = self._partner_move(node, p_pos, p_hdg, p[1])
            else:
                p = ctx.social.action_distributions(scene, [0], pos[None])
            node.p_s = p[0]
            node.p_r = ctx.reference.action_distribution(self._paths[EGO], node.progress[EGO],
                                                         pos, hdg)
        node.pos, node.hdg = pos, hdg
        node.valid = self._valid(node, pos)
        node.n_sa = np.zeros(prims.size)
        node.q = np.zeros(prims.size)
        if node.mover == EGO and not node.partner_active:
            node.q[(node.gate > 0) & node.valid] = 1.0   # a known terminal: +1 without a visit
        node.pr = node.p_r.copy()
        node.expanded = True
        if not node.valid.any():
            node.terminal = -1.0
            return -1.0
        if node.mover == PARTNER and node.partner_move is not None and self._ego_lands(node):
            node.terminal = 1.0
            return 1.0
        node.value = self._leaf_value(node)
        return node.value

    def _ego_lands(self, node: _Node) -> bool:
        """At a partner node: does the ego's pending primitive cross its gate?"""
        return bool(self._runways[EGO].gate_crossing(node.pending_track[None], self.ctx.rules.gate,
                                                     self.ctx.airport.field_elevation)[0])

    def _rollout(self, s: AircraftState):
        return self.ctx.primitives.rollout_state(s, self._scene.wind_en)

    def _partner_move(self, node: _Node, pos, hdg, p_s):
        """The partner's primitives from its state at an ego node, with its
        social and reference terms (shared by every partner node below)."""
        p_r = self.ctx.reference.action_distribution(self._paths[PARTNER], node.progress[PARTNER],
                                                     pos, hdg)
        return pos, hdg, p_s, p_r

    def _valid(self, node: _Node, pos: np.ndarray) -> np.ndarray:
        """Prune primitives that lose separation, go below the floor before the
        threshold, or leave the planning area.

        The ego also keeps clear of the partner's most likely primitives (the
        social module's top few): the partner's own ply assumes it yields to
        the ego, and when every aircraft runs this planner each would
        otherwise expect the other to give way. If that leaves no action,
        the ego falls back to relying on the partner's ply."""
        ctx = self.ctx
        runway = self._runways[node.mover]
        gate = runway.gate_crossing(pos, ctx.rules.gate, ctx.airport.field_elevation)
        node.gate = gate
        valid = self._flyable(pos, gate, runway=runway)
        bg = self._background.tracks(node.depth) if self.params.background_check else None
        if node.mover == PARTNER:
            # the partner must keep clear of the ego; a conflict it cannot avoid
            # with a background aircraft is theirs, not the ego's, and must not
            # make every ego move look like a loss. Nor must its floor: on its
            # last few hundred metres to the threshold it is below it, and
            # would otherwise leave the ego behind it no move at all
            if not valid.any():
                valid = self._flyable(pos, gate, floor=False)
            valid &= ~self._clear_of(pos, node.pending_track[None])
            if bg is not None:
                clear = ~self._clear_of(pos, bg)
                if (valid & clear).any():
                    valid &= clear
            return valid
        if bg is not None:
            valid &= ~self._clear_of(pos, bg)
        # the ego: also clear of the partner's likely primitives and, on the
        # first step, of every background agent's likely primitives
        likely = []
        if node.partner_active:
            p_pos, _, p_s, _ = node.partner_move
            likely.append(p_pos[_likely(self.ctx.primitives, p_s, node.partner_move[3],
                                         self.params.likely_actions, self._horizontal_only,
                                         node.states[PARTNER], self.params.likely_by_family)])
        if bg is not None and (node.depth == 0 or self.params.likely_every_depth):
            more = self._background.likely_at(node.depth)
            if more is not None:
                likely.append(more)
        valid = self._runway_free(node, gate, valid)
        if likely:
            clear = valid & ~self._clear_of(pos, np.concatenate(likely))
            robust = (clear & self._safe_whatever_they_do(node, pos)
                      if node.depth == 0 and self.params.robust_first_move else None)
            if robust is not None and robust.any():
                valid = robust
            elif clear.any():
                valid = clear
        return valid

    def _runway_free(self, node: _Node, gate: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """No landing on a runway another aircraft crossed the threshold of
        (or rolls out on) less than `landing_gap_s` before: the ego extends,
        turns or goes around instead. Further down the tree the rule is
        strict, so a node whose every move lands too soon is a dead end and
        the search turns away while it still can; at the root, where every
        safe move would land, it lands (the AUTO landing's watch over the
        final then goes around if the runway is still occupied)."""
        gap = self.ctx.params.landing_gap_s
        landing = (gate > 0) & valid
        if gap <= 0 or not landing.any():
            return valid
        others = list(self._background.crossings) + list(node.busy)
        if node.partner_active and self._partner_strip:      # the partner's likeliest move this step
            p_pos, _, p_s, _ = node.partner_move
            best = int(np.argmax(np.where(self.ctx.primitives.flyable, p_s, -1.0)))
            j = int(self._runways[PARTNER].gate_crossing(p_pos[best][None], self.ctx.rules.gate,
                                                         self.ctx.airport.field_elevation)[0])
            if j:
                others.append(node.states[PARTNER].t + float(self.ctx.primitives.times[j - 1]))
        others = np.array(others)
        if not len(others):
            return valid
        t = node.states[EGO].t + self.ctx.primitives.times[np.maximum(gate, 1) - 1]
        since = t[:, None] - others[None, :]
        occupied = landing & ((since >= 0) & (since < gap)).any(axis=1)
        if occupied.any() and (node.depth > 0 or (valid & ~occupied).any()):
            return valid & ~occupied
        return valid

    def _safe_whatever_they_do(self, node: _Node, pos: np.ndarray) -> np.ndarray:
        """(A,) the ego's first moves that keep separation over the next step
        against every move of every other airborne aircraft. The move is
        committed for 20 s and the others choose theirs at the same time, so
        where such moves exist they are the only ones taken: then no pair of
        choices can lose separation within the step, whoever misjudges whom."""
        every = []
        if node.partner_active:
            every.append(node.partner_move[0][_every_move(self.ctx.primitives, self._horizontal_only)])
        bg = self._background.every_now()
        if bg is not None:
            every.append(bg)
        if not every:
            return np.ones(len(pos), dtype=bool)
        return ~self._clear_of(pos, np.concatenate(every))

    def _flyable(self, pos: np.ndarray, gate: np.ndarray, floor: bool = True, runway=None) -> np.ndarray:
        """(A,) primitives that stay above the floor until the threshold and
        inside the planning area."""
        ctx = self.ctx
        far = (pos[:, 1:, 0] ** 2 + pos[:, 1:, 1] ** 2).max(axis=1) > ctx.params.offtrack_radius ** 2
        ok = ~far & ctx.primitives.flyable
        if not floor:
            return ok
        return ctx.above_floor(pos, gate, runway, ctx.primitives.airspeed) & ok

    def _clear_of(self, pos: np.ndarray, others: np.ndarray) -> np.ndarray:
        """(A,) True where primitive tracks lose separation with any of `others`."""
        if pos is not self._reach_of[0]:
            self._reach_of = (pos, excursion(pos)[:, None])
        return violates(pos[:, None], others[None], self.ctx.params.separation,
                        self._reach_of[1]).any(axis=1)

    def _child(self, node: _Node, a: int) -> _Node:
        prims = self.ctx.primitives
        pos, hdg = node.pos[a], node.hdg[a]
        if node.mover == EGO:
            if node.gate[a] and not node.partner_active:
                return _Node(node.depth, EGO, node.states, node.tracks, node.headings,
                             False, terminal=1.0)
            if node.partner_active:     # a landing too: +1 only if the partner has a safe move
                child = _Node(node.depth, PARTNER, node.states, node.tracks, node.headings, True,
                              pending=a, pending_track=pos, pending_heading=hdg)
                child.partner_move = node.partner_move
                child.progress = node.progress
                child.busy = node.busy
                return child
            ego = end_state(prims, a, node.states[EGO], pos, hdg)
            child = _Node(node.depth + 1, EGO, (ego, None), (pos, None), (hdg, None), False)
        else:
            ego_a = node.pending
            ego = end_state(prims, ego_a, node.states[EGO], node.pending_track, node.pending_heading)
            partner = end_state(prims, a, node.states[PARTNER], pos, hdg)
            landed = bool(node.gate[a])
            child = _Node(node.depth + 1, EGO, (ego, None if landed else partner),
                          (node.pending_track, None if landed else pos),
                          (node.pending_heading, None if landed else hdg), not landed)
            if landed and self._partner_strip:
                child.busy = node.busy + (node.states[PARTNER].t + float(prims.times[node.gate[a] - 1]),)
        child.busy = child.busy or node.busy
        child.progress = node.progress      # a hint; the child finds its own on expansion
        if child.depth >= self.params.max_depth:
            child.terminal = self._leaf_value(child)
        return child

    def _leaf_value(self, node: _Node) -> float:
        """Cost-map value of the playing agents' latest tracks. At a partner
        node the ego's pending track stands for the ego. Observed histories
        (root level) carry no headings and are not scored."""
        if node.mover == PARTNER:
            items = [(node.pending_track, node.pending_heading)]
        else:
            items = [(node.tracks[EGO], node.headings[EGO])]
        if node.partner_active:
            items.append((node.tracks[PARTNER], node.headings[PARTNER]))
        items = [(t, h) for t, h in items if h is not None]
        if not items:
            return 0.0
        return self.ctx.costmap.leaf_value(np.stack([t for t, _ in items]),
                                           np.stack([h for _, h in items]), self._runway_index)

    def _node_scene(self, node: _Node) -> Scene:
        """The joint scene at a node for the social module: ego, partner, background."""
        ego_s, partner_s = node.states
        agents = [Agent(self._ego.id, ego_s, self._ego.goal, _history(node.tracks[EGO], ego_s))]
        if node.partner_active:
            partner = Agent(self._partner.id, partner_s, self._partner.goal,
                            _history(node.tracks[PARTNER], partner_s))
            agents.append(partner)
        agents.extend(self._background.agents_at(node.depth))
        return Scene(ego_s.t, agents[0], tuple(agents[1:]), self._scene.wind_en)

    def _choose(self, root: _Node) -> tuple[int, float | None]:
        if root.terminal is not None or not root.valid.any():
            # no action keeps separation: take the one that keeps the most
            return self._least_bad(root), -1.0
        if root.n_sa.sum() == 0:
            a = self._select(root)
            return a, None
        if not (root.valid & (root.n_sa > 0) & (root.q > -1.0 + 1e-9)).any():
            # every move searched lost separation further on (and those were
            # pruned): an unsearched one is no better a guess than any other,
            # so take the one that keeps the most
            return self._least_bad(root), -1.0
        key = np.where(root.valid, root.n_sa + 1e-6 * (root.q - root.q.min()), _NEG)
        a = int(np.argmax(key))
        return a, float(root.q[a])

    def _least_bad(self, root: _Node) -> int:
        """No primitive keeps separation: among the flyable ones (if none is,
        those whose lowest point is highest), the one whose closest approach
        to anyone is largest (capped, so that ties fall to the reference),
        ties to the best p_r."""
        pos = root.pos
        closest = np.full(len(pos), 5000.0)
        bg = self._background.tracks(0)
        if bg is not None:
            closest = np.minimum(closest, min_horizontal_distance(pos[:, None], bg[None]).min(axis=1))
        if self._partner is not None:
            guess = self.ctx.primitives.rollout_motion(self._partner.state, self._scene.wind_en)
            closest = np.minimum(closest, min_horizontal_distance(pos, guess[None]))
        flyable = self._flyable(pos, root.gate, runway=self._runways[EGO])
        if not flyable.any():
            # nothing stays above the floor (already low, off the final) or in the planning area:
            # height first. Ranked by separation and the reference alone, a 30-degree turn down
            # toward the runway at 80 ft AGL 1.9 km out flew into the ground (seed 21, 3 agents,
            # MAVLink world, episode 12)
            can = self._flyable(pos, root.gate, floor=False)
            lowest = np.where(can if can.any() else True, pos[:, 1:, 2].min(axis=1), -np.inf)
            flyable = lowest >= lowest.max() - LEAST_BAD_HEIGHT_TOLERANCE_M
        score = np.where(flyable, closest + root.p_r, -np.inf)
        return int(np.argmax(score))


def _history(track, state: AircraftState) -> np.ndarray:
    return track if track is not None else state.position[None, :]


def _every_move(prims, horizontal_only: bool) -> np.ndarray:
    """Indices standing for every move: one per horizontal family when only
    horizontal separation counts (the others differ only in climb)."""
    return prims.family_first if horizontal_only else np.arange(prims.size)


def _likely(prims, p_s: np.ndarray, p_r: np.ndarray, k: int, horizontal_only: bool,
            state: AircraftState, by_family: bool = False) -> np.ndarray:
    """Indices of the k most likely primitives under the social module, the
    k best for following the reference (other pilots fly the pattern), and
    the one closest to what the aircraft is doing now (whatever a model
    predicts, it may just carry on). For a horizontal-only separation check
    one primitive per airspeed/bank family is enough: the others differ
    only in climb."""
    vh = max(state.horizontal_speed, 1.0)
    as_is = prims.nearest(state.airspeed, math.atan(state.turn_rate * vh / G), state.climb_rate)
    if by_family:       # the k turn families with the most social mass, each's likeliest member
        fam = prims.family
        mass = np.bincount(fam, weights=p_s)
        social = [int(np.flatnonzero(fam == f)[np.argmax(p_s[fam == f])])
                  for f in np.argsort(-mass)[:k]]
    else:
        social = np.argsort(-p_s)[:k]
    idx = np.union1d(np.union1d(social, np.argsort(-p_r)[:k]), [as_is])
    if horizontal_only:
        _, first = np.unique(prims.family[idx], return_index=True)
        idx = idx[first]
    return idx
