"""The tree search, as mctx shapes it: small functions over an explicit
per-decision state (`Search`) and the tree's nodes (companion.sorts.tree).

    simulate   one pass from the root: select down to a leaf, expand it, back up
    select     U = Q + c1 * sqrt(N(s)) / (N(s,a) + 1) * p_s + c2 * P_R   (Eq. 5-7)
    expand     the mover's primitives, their priors and the allowed ones
    backward   the value and the reference term backed up along the path

An unexpanded node is a leaf: its value is the cost map (no rollout); the
goal is +1 and an unavoidable loss of separation -1.
"""
from __future__ import annotations

import math

import numpy as np

from ..types import Agent, AircraftState, Scene
from . import masks
from .base import timer
from .context import end_state
from .params import MctsParams
from .state import Search
from .tree import EGO, PARTNER, Node, PartnerMoves, PendingMove

NEG = -np.inf                # a move pruned: never selected


def run(search: Search, root: Node, budget: float, t0: float) -> int:
    """Expand the root and simulate until the simulation count or the time
    budget (0: none) runs out; returns the simulations made."""
    sims, slowest = 0, 0.0
    expand(search, root)
    while root.terminal is None and sims < search.params.simulations:
        now = timer()
        if budget > 0 and (now - t0) + slowest > budget:
            break
        simulate(search, root)
        slowest = max(slowest, timer() - now)
        sims += 1
    return sims


def simulate(search: Search, root: Node) -> None:
    node, path = root, []
    while True:
        if node.terminal is not None:
            value = node.terminal
            break
        if not node.expanded:
            value = expand(search, node)
            if node.terminal is not None:
                value = node.terminal
            break
        a = select(node, search.params)
        path.append((node, a))
        next_node = node.children.get(a)
        if next_node is None:
            next_node = child(search, node, a)
            node.children[a] = next_node
        if not next_node.expanded and next_node.terminal is None:
            value = expand(search, next_node)
            if next_node.terminal is not None:
                value = next_node.terminal
                if value < 0 and node.valid.sum() > 1:
                    node.valid[a] = False     # no safe move follows: prune the edge
            break
        node = next_node
    backward(path, value)


def backward(path: list[tuple[Node, int]], value: float) -> None:
    """Back the value up every edge of the path, with the reference term:
    the mean p_r of the path below each edge (Eq. 6)."""
    h = np.array([n.p_r[a] for n, a in path])
    suffix = np.cumsum(h[::-1])[::-1] / np.arange(len(h), 0, -1) if len(h) else h
    for (n, a), hr in zip(path, suffix, strict=True):
        k = n.edge_visits[a]
        n.q[a] = (k * n.q[a] + value) / (k + 1)
        n.p_r_mean[a] = (k * n.p_r_mean[a] + hr) / (k + 1)
        n.edge_visits[a] = k + 1
        n.visits += 1


def select(node: Node, p: MctsParams) -> int:
    u = node.q + p.c1 * math.sqrt(node.visits) / (node.edge_visits + 1.0) * node.p_s + p.c2 * node.p_r_mean
    return int(np.argmax(np.where(node.valid, u, NEG)))


def expand(search: Search, node: Node) -> float:
    """The mover's primitives from the node's state, its priors and allowed
    moves; returns the node's value (terminal or the cost map's)."""
    ctx, prims = search.ctx, search.ctx.primitives
    if node.mover == PARTNER:
        # the partner's options were rolled out at the ego node above
        m = node.partner_moves
        pos, hdg, node.p_s, node.p_r = m.pos, m.hdg, m.p_s, m.p_r
    else:
        s: AircraftState = node.states[EGO]
        if node.depth > 0:     # progress along the paths, searched from the parent's
            hint = node.progress
            node.progress = (
                ctx.reference.locate(s, search.paths[EGO], hint[EGO]),
                ctx.reference.locate(node.states[PARTNER], search.paths[PARTNER], hint[PARTNER])
                if node.partner_active else None)
        pos, hdg = search.rollout(s)
        scene = node_scene(search, node)
        if node.partner_active:       # one social call for both players
            p_pos, p_hdg = search.rollout(node.states[PARTNER])
            p = ctx.social.action_distributions(scene, [0, 1], np.stack([pos, p_pos]))
            p_r = ctx.reference.action_distribution(search.paths[PARTNER], node.progress[PARTNER],
                                                    p_pos, p_hdg)
            node.partner_moves = PartnerMoves(p_pos, p_hdg, p[1], p_r)
        else:
            p = ctx.social.action_distributions(scene, [0], pos[None])
        node.p_s = p[0]
        node.p_r = ctx.reference.action_distribution(search.paths[EGO], node.progress[EGO], pos, hdg)
    node.pos, node.hdg = pos, hdg
    node.valid = allowed(search, node, pos)
    node.edge_visits = np.zeros(prims.size)
    node.q = np.zeros(prims.size)
    if node.mover == EGO and not node.partner_active:
        node.q[(node.gate > 0) & node.valid] = 1.0   # a known terminal: +1 without a visit
    node.p_r_mean = node.p_r.copy()
    node.expanded = True
    if not node.valid.any():
        node.terminal = -1.0
        return -1.0
    if node.mover == PARTNER and node.partner_moves is not None and ego_lands(search, node):
        node.terminal = 1.0
        return 1.0
    node.value = leaf_value(search, node)
    return node.value


def allowed(search: Search, node: Node, pos: np.ndarray) -> np.ndarray:
    """The mover's moves the search may take: flyable, clear of the other
    player and the background, free to land, and, for the ego, clear of the
    others' likely moves where that leaves a move (and robust on the first
    step, where asked for and possible). Sets the node's gate crossings."""
    ctx = search.ctx
    runway = search.runways[node.mover]
    gate = runway.gate_crossing(pos, ctx.rules.gate, ctx.airport.field_elevation)
    node.gate = gate
    valid = masks.flyable(ctx, pos, gate, runway=runway)
    bg = search.background.tracks(node.depth) if search.params.background_check else None
    if node.mover == PARTNER:
        # the partner must keep clear of the ego; a conflict it cannot avoid
        # with a background aircraft is theirs, not the ego's, and must not
        # make every ego move look like a loss. Nor must its floor: on its
        # last few hundred metres to the threshold it is below it, and
        # would otherwise leave the ego behind it no move at all
        if not valid.any():
            valid = masks.flyable(ctx, pos, gate, floor=False)
        clear_of_ego, clear_of_bg = search.clear_of_each(pos, masks.ego_move(node), bg)
        valid &= clear_of_ego
        if clear_of_bg is not None and (valid & clear_of_bg).any():
            valid &= clear_of_bg
        return valid
    likely = masks.likely_tracks(search, node, background=bg is not None)
    robust = node.depth == 0 and search.params.robust_first_move and likely is not None
    clear_of_bg, clear_of_likely, clear_of_every = search.clear_of_each(
        pos, bg, likely, masks.every_track(search, node) if robust else None)
    if clear_of_bg is not None:
        valid &= clear_of_bg
    valid = masks.runway_free(search, node, gate, valid)
    if clear_of_likely is not None:
        clear = valid & clear_of_likely
        firm = clear if clear_of_every is None else clear & clear_of_every   # nobody airborne: all are
        if robust and firm.any():
            valid = firm
        elif clear.any():
            valid = clear
    return valid


def ego_lands(search: Search, node: Node) -> bool:
    """At a partner node: does the ego's pending primitive cross its gate?"""
    ctx = search.ctx
    return bool(search.runways[EGO].gate_crossing(node.pending.track[None], ctx.rules.gate,
                                                  ctx.airport.field_elevation)[0])


def child(search: Search, node: Node, a: int) -> Node:
    """The node move `a` leads to: the partner's reply to an ego move, or
    the next step once both have moved."""
    prims = search.ctx.primitives
    pos, hdg = node.pos[a], node.hdg[a]
    if node.mover == EGO:
        if node.gate[a] and not node.partner_active:
            return Node(node.depth, EGO, node.states, node.tracks, node.headings, False, terminal=1.0)
        if node.partner_active:     # a landing too: +1 only if the partner has a safe move
            return Node(node.depth, PARTNER, node.states, node.tracks, node.headings, True,
                        pending=PendingMove(a, pos, hdg), partner_moves=node.partner_moves,
                        progress=node.progress, busy=node.busy)
        ego = end_state(prims, a, node.states[EGO], pos, hdg)
        nxt = Node(node.depth + 1, EGO, (ego, None), (pos, None), (hdg, None), False)
    else:
        move = node.pending
        ego = end_state(prims, move.action, node.states[EGO], move.track, move.heading)
        partner = end_state(prims, a, node.states[PARTNER], pos, hdg)
        landed = bool(node.gate[a])
        nxt = Node(node.depth + 1, EGO, (ego, None if landed else partner),
                   (move.track, None if landed else pos),
                   (move.heading, None if landed else hdg), not landed)
        if landed and search.partner_strip:
            nxt.busy = node.busy + (node.states[PARTNER].t + float(prims.times[node.gate[a] - 1]),)
    nxt.busy = nxt.busy or node.busy
    nxt.progress = node.progress      # a hint; the node finds its own on expansion
    if nxt.depth >= search.params.max_depth:
        nxt.terminal = leaf_value(search, nxt)
    return nxt


def leaf_value(search: Search, node: Node) -> float:
    """Cost-map value of the playing agents' latest tracks. At a partner
    node the ego's pending track stands for the ego. Observed histories
    (root level) carry no headings and are not scored."""
    if node.mover == PARTNER:
        items = [(node.pending.track, node.pending.heading)]
    else:
        items = [(node.tracks[EGO], node.headings[EGO])]
    if node.partner_active:
        items.append((node.tracks[PARTNER], node.headings[PARTNER]))
    items = [(t, h) for t, h in items if h is not None]
    if not items:
        return 0.0
    return search.ctx.costmap.leaf_value(np.stack([t for t, _ in items]),
                                         np.stack([h for _, h in items]), search.runway_index)


def node_scene(search: Search, node: Node) -> Scene:
    """The joint scene at a node for the social module: ego, partner, background."""
    ego, partner = search.scene.ego, search.partner
    ego_s, partner_s = node.states
    agents = [Agent(ego.id, ego_s, ego.goal, _history(node.tracks[EGO], ego_s))]
    if node.partner_active:
        agents.append(Agent(partner.id, partner_s, partner.goal, _history(node.tracks[PARTNER], partner_s)))
    agents.extend(search.background.agents_at(node.depth))
    return Scene(ego_s.t, agents[0], tuple(agents[1:]), search.scene.wind_en)


def _history(track, state: AircraftState) -> np.ndarray:
    return track if track is not None else state.position[None, :]
