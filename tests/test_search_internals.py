"""Unit tests of the search's own parts (companion.sorts' internals): the
one test file allowed past the package's public API."""
from __future__ import annotations

import math

import numpy as np

from companion.sorts import load_planner_params, make_planner
from companion.sorts.background import Background
from companion.sorts.moves import likely_moves
from companion.types import Agent, AircraftState, Scene
from companion.airspace.arrivals import ring_arrival


def test_likely_moves_by_family_cover_distinct_turns():
    """`likely_by = "family"`: a p_s concentrated on one turn (its climbs) still
    yields k distinct turn families to keep clear of, not one."""
    prims = load_planner_params().primitives
    n = prims.count if hasattr(prims, "count") else len(prims.airspeed)
    fam = prims.family
    first = np.flatnonzero(fam == fam[0])
    p_s = np.full(n, 1e-4)
    p_s[first] = 1.0                          # all the mass on one family
    p_s[np.flatnonzero(fam != fam[0])[:3]] = 0.05
    p_s /= p_s.sum()
    p_r = np.full(n, 1.0 / n)
    state = AircraftState(0, 0, 0, 1000, 0, 45.0)
    by_prim = likely_moves(prims, p_s, p_r, 3, True, state, by_family=False)
    by_fam = likely_moves(prims, p_s, p_r, 3, True, state, by_family=True)
    social_fams = lambda idx: set(fam[idx]) - set(fam[np.argsort(-p_r)[:3]])  # noqa: E731
    assert len(set(fam[by_fam])) > len(set(fam[by_prim]))
    assert fam[0] in set(fam[by_fam]) and len(social_fams(by_fam)) >= 2


def test_the_background_s_likely_moves_at_every_depth_leave_the_context_alone(ctx, airport, rules):
    """With likely_every_depth the tree keeps the ego clear of every other
    aircraft's likely moves at each depth; finding where they are on their
    patterns deeper in the tree does not move the context's own progress."""
    from dataclasses import replace as rep
    a = Agent("a", ring_arrival(airport, math.radians(60), 8000.0, 500.0, 50.0), "26")
    b = Agent("b", ring_arrival(airport, math.radians(200), 8000.0, 500.0, 50.0), "26")
    c = Agent("c", ring_arrival(airport, math.radians(300), 8000.0, 500.0, 50.0), "26")
    scene = Scene(0.0, a, (b, c))
    off = Background(ctx, scene, [1, 2])
    assert off.likely_at(0) is not None and off.likely_at(2) is None
    ctx.params = rep(ctx.params, mcts=rep(ctx.params.mcts, likely_every_depth=True))
    before = dict(ctx._progress)
    assert {"b", "c"} <= set(before)
    on = Background(ctx, scene, [1, 2])
    assert np.array_equal(on.likely_at(0), off.likely_at(0))
    deep = on.likely_at(2)
    assert deep is not None and deep.shape[1:] == off.likely_at(0).shape[1:]
    assert {k: v for k, v in ctx._progress.items() if k in before} == before
    d = make_planner("sorts", ctx).decide(scene)
    assert 0 <= d.action < ctx.primitives.size
