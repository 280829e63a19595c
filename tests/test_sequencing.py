"""Spacing in the pattern: a planner flying to a landing extends its
downwind for the landing gap behind the aircraft ahead (as pattern pilots
do), and leaves its path alone when the gap is there or the base is behind."""
import math

import numpy as np

from companion import units
from companion.autonomy.sequencing import Sequencer
from companion.types import Agent, AircraftState


def _on_downwind(ctx, airport, rw, ident="OWN", ahead_of_base_s=40):
    """An arrival's reference from 8 km out, and the aircraft on its downwind
    `ahead_of_base_s` before the base turn."""
    e, n = rw.from_runway(-3000.0, 8000.0)
    start = AircraftState(0.0, float(e), float(n), airport.pattern_altitude + 150, rw.heading, 50.0)
    path = ctx.reference_path(Agent(ident, start, rw.ident))
    base = int(np.flatnonzero(path.leg == path.leg_names.index("base"))[0])
    i = int(np.searchsorted(path.time, path.time[base] - ahead_of_base_s))
    assert path.leg_at(i) == "downwind"
    e, n, z = path.points[i]
    return Agent(ident, AircraftState(0.0, float(e), float(n), float(z), float(path.track[i]), 50.0), rw.ident)


def _final(airport, rw, distance, t=0.0):
    e, n = rw.from_runway(-distance, 0.0)
    return AircraftState(t, float(e), float(n), airport.field_elevation + distance * math.tan(math.radians(3)),
                         rw.heading, units.kt_to_mps(70))


def _remaining(ctx, ego):
    path = ctx.reference_path(ego)
    k = ctx.progress(ego)
    i = list(path.leg_names).index("rollout")
    first = int((path.leg[k:] == i).argmax()) + k
    return float(path.time[first] - path.time[k])


def test_a_short_gap_behind_the_aircraft_on_final_extends_the_downwind(ctx, airport, rules):
    rw = airport.runway("26")
    ego = _on_downwind(ctx, airport, rw)
    ahead = Agent("A2", _final(airport, rw, 2500.0), "26")
    before = _remaining(ctx, ego)
    seq = Sequencer(units.nm_to_m(2.0))
    why = seq.update(ctx, ego, [ahead], 80.0)
    assert why is not None and why.startswith("sequencing:") and "behind A2 (spacing 80 s)" in why
    assert 0 < seq.extension <= units.nm_to_m(2.0)
    gap_before = before - airport.judged_eta(rw, ahead.state, ctx.rules_of("OWN"))
    after = _remaining(ctx, ego)
    assert after > before + 0.8 * (80.0 - gap_before), "the new path lands about the deficit later"
    assert ctx.reference_path(ego).leg_at(ctx.progress(ego)) == "downwind", "no new entry from the downwind"
    # the gap is there now: the path is left alone
    assert seq.update(ctx, ego, [ahead], 80.0) is None
    assert _remaining(ctx, ego) == after


def test_no_extension_without_need(ctx, airport, rules):
    rw = airport.runway("26")
    ego = _on_downwind(ctx, airport, rw)
    path = ctx.reference_path(ego)
    ahead = Agent("A2", _final(airport, rw, 1200.0), "26")
    e, n = rw.from_runway(-6000.0, 7000.0)
    behind = Agent("A3", AircraftState(0.0, float(e), float(n), airport.pattern_altitude, rw.heading, 50.0), "26")
    landed = Agent("A4", AircraftState(0.0, *map(float, rw.from_runway(300.0, 0.0)), airport.field_elevation,
                                       rw.heading, 10.0), "26", airborne=False)
    other_runway = Agent("A5", _final(airport, airport.runway("08"), 1200.0), "08")
    seq = Sequencer(units.nm_to_m(2.0))
    assert seq.update(ctx, ego, [ahead], 0.0) is None, "the landing gap switched off"
    assert seq.update(ctx, ego, [ahead], 20.0) is None, "a gap already wider than asked"
    assert seq.update(ctx, ego, [behind, landed, other_runway], 80.0) is None
    assert ctx.reference_path(ego) is path and seq.extension == 0.0
    on_final = Agent("OWN", _final(airport, rw, 2500.0), "26")
    ctx.forget("OWN")
    assert seq.update(ctx, on_final, [ahead], 80.0) is None, "past the base turn: the hold and the go-around decide"
