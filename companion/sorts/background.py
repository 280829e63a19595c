"""The aircraft outside the playing pair: advanced by the social module's
most likely primitive in one joint rollout shared by the whole tree, with
their likely moves (what the ego keeps clear of) and when they cross the
ego's strip's threshold (what the landing gap counts from)."""
from __future__ import annotations

import math

import numpy as np

from ..types import Agent, Scene
from .context import PlanningContext, end_state
from .moves import every_move, likely_moves


def same_strip(a, b) -> bool:
    """Two landing directions of one strip of concrete (or the same one)."""
    if a.ident == b.ident:
        return True
    far = a.threshold + a.along * a.length
    return bool(np.hypot(*(far - b.threshold)) < 150.0)


class Background:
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
                        likely.append(pos[0, likely_moves(prims, p[row], p_r, k, self._horizontal_only, s,
                                                          self.ctx.params.mcts.likely_by_family)])
                elif not self._tracks:     # rolling out: no pattern to follow
                    likely.append(pos[0, likely_moves(prims, p[row], p[row], k, self._horizontal_only, s,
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
        pick = every_move(self.ctx.primitives, self._horizontal_only)
        return np.concatenate([pos[pick] for pos in self._first_moves])

    def agents_at(self, depth: int) -> list[Agent]:
        self.tracks(depth)
        return [self._states[depth][i] for i in self.indices] if self.indices else []
