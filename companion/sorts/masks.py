"""The search's pruning, one named rule each. `flyable` and `runway_free`
return (A,) True for the moves that are *clear*; the separation rules say
which of the others' tracks a move must keep clear of (`ego_move`,
`likely_tracks`, `every_track`), and the search checks a node's moves
against all of them in one pass (Search.clear_of_each). A node's allowed
moves read as the conjunction (companion.sorts.search.allowed)."""
from __future__ import annotations

import numpy as np

from ..airspace.airport import Runway
from .context import PlanningContext
from .moves import every_move, likely_moves
from .state import Search
from .tree import EGO, PARTNER, Node


def flyable(ctx: PlanningContext, pos: np.ndarray, gate: np.ndarray, runway: Runway | None = None,
            floor: bool = True) -> np.ndarray:
    """Primitives that stay inside the planning area and (with `floor`) above
    the floor until the threshold (PlanningContext.above_floor)."""
    far = (pos[:, 1:, 0] ** 2 + pos[:, 1:, 1] ** 2).max(axis=1) > ctx.params.offtrack_radius ** 2
    ok = ~far & ctx.primitives.flyable
    if not floor:
        return ok
    return ctx.above_floor(pos, gate, runway, ctx.primitives.airspeed) & ok


def ego_move(node: Node) -> np.ndarray:
    """At a partner node: the ego's pending move, which the partner's replies
    keep clear of (the partner's ply assumes it yields to the ego)."""
    return node.pending.track[None]


def likely_tracks(search: Search, node: Node, background: bool) -> np.ndarray | None:
    """At an ego node: the partner's likely moves and, on the first step (or
    every step with `likely_every_depth`) and with `background`, every
    background aircraft's; None with nobody to be clear of. When every
    aircraft runs this planner each would otherwise expect the other to give
    way."""
    p = search.params
    likely = []
    if node.partner_active:
        m = node.partner_moves
        likely.append(m.pos[likely_moves(search.ctx.primitives, m.p_s, m.p_r, p.likely_actions,
                                         search.horizontal_only, node.states[PARTNER], p.likely_by_family)])
    if background and (node.depth == 0 or p.likely_every_depth):
        more = search.background.likely_at(node.depth)
        if more is not None:
            likely.append(more)
    return np.concatenate(likely) if likely else None


def every_track(search: Search, node: Node) -> np.ndarray | None:
    """Every move of every other airborne aircraft over the next step, for a
    robust first move; None with nobody airborne. The move is committed for
    20 s and the others choose theirs at the same time, so where moves clear
    of all these exist they are the only ones taken: then no pair of choices
    can lose separation within the step, whoever misjudges whom."""
    every = []
    if node.partner_active:
        every.append(node.partner_moves.pos[every_move(search.ctx.primitives, search.horizontal_only)])
    bg = search.background.every_now()
    if bg is not None:
        every.append(bg)
    return np.concatenate(every) if every else None


def runway_free(search: Search, node: Node, gate: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The moves that do not land on a runway another aircraft crossed the
    threshold of (or rolls out on) less than `landing_gap_s` before (`valid`
    and'ed in): the ego extends, turns or goes around instead. Further down
    the tree the rule is strict, so a node whose every move lands too soon
    is a dead end and the search turns away while it still can; at the
    root, where every safe move would land, it lands (the AUTO landing's
    watch over the final then goes around if the runway is still occupied)."""
    ctx = search.ctx
    gap = ctx.params.landing_gap_s
    landing = (gate > 0) & valid
    if gap <= 0 or not landing.any():
        return valid
    others = list(search.background.crossings) + list(node.busy)
    if node.partner_active and search.partner_strip:      # the partner's likeliest move this step
        m = node.partner_moves
        best = int(np.argmax(np.where(ctx.primitives.flyable, m.p_s, -1.0)))
        j = int(search.runways[PARTNER].gate_crossing(m.pos[best][None], ctx.rules.gate,
                                                      ctx.airport.field_elevation)[0])
        if j:
            others.append(node.states[PARTNER].t + float(ctx.primitives.times[j - 1]))
    others = np.array(others)
    if not len(others):
        return valid
    t = node.states[EGO].t + ctx.primitives.times[np.maximum(gate, 1) - 1]
    since = t[:, None] - others[None, :]
    occupied = landing & ((since >= 0) & (since < gap)).any(axis=1)
    if occupied.any() and (node.depth > 0 or (valid & ~occupied).any()):
        return valid & ~occupied
    return valid
