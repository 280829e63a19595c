"""The stabilised-approach gate: below 500 ft AGL on the final, an aircraft
that is not aligned, on the glide path and on speed goes around."""
import math
from dataclasses import replace

import pytest

from companion import units
from companion.aircraft import ApproachProfile
from companion.autonomy.approach import unstabilised
from companion.autonomy.pilot import Landing, PlannerPilot
from companion.sorts import make_planner
from companion.types import Agent, AircraftState, Scene


@pytest.fixture(scope="module")
def approach():
    return ApproachProfile.load()


def on_final(airport, rw, distance, height_ft, speed_kt=65.0, lateral=0.0, heading_off_deg=0.0):
    e, n = rw.from_runway(-distance, lateral)
    return AircraftState(0.0, float(e), float(n), airport.field_elevation + units.ft_to_m(height_ft),
                         (rw.heading + math.radians(heading_off_deg)) % (2 * math.pi), units.kt_to_mps(speed_kt))


def glide_ft(approach, distance):
    return units.m_to_ft((approach.aim_distance + distance) * math.tan(approach.glide_slope))


def test_the_gate_is_500_ft_in_the_c172p_file(approach):
    assert approach.stabilised_height == pytest.approx(units.ft_to_m(500))


def test_established_on_speed_and_path_passes(airport, approach):
    rw = airport.runway("26")
    assert unstabilised(rw, on_final(airport, rw, 1500, glide_ft(approach, 1500)), airport.field_elevation,
                        approach) is None


@pytest.mark.parametrize("case, kwargs, word", [
    ("off the centreline", dict(lateral=300.0), "not established"),
    ("crossing the final at 40 deg", dict(heading_off_deg=40.0), "not established"),
    ("fast", dict(speed_kt=100.0), "fast"),
    ("low", dict(height_ft_delta=-200.0), "low"),
])
def test_unstabilised_below_the_gate(airport, approach, case, kwargs, word):
    rw = airport.runway("26")
    delta = kwargs.pop("height_ft_delta", 0.0)
    s = on_final(airport, rw, 1500, glide_ft(approach, 1500) + delta, **kwargs)
    why = unstabilised(rw, s, airport.field_elevation, approach)
    assert why is not None and word in why, case


def test_no_gate_above_500_ft_or_off_the_final(airport, approach):
    rw = airport.runway("26")
    high = on_final(airport, rw, 4500, 600, lateral=400.0)                 # above the gate
    base = on_final(airport, rw, 1500, 400, lateral=1200.0, heading_off_deg=90)   # on base, low
    beyond = on_final(airport, rw, -800, 300)                              # over the runway
    for s in (high, base, beyond):
        assert unstabilised(rw, s, airport.field_elevation, approach) is None


def test_the_pilot_goes_around_at_the_gate_instead_of_pressing_on(ctx, airport, rules, approach):
    rw = airport.runway("26")
    own = on_final(airport, rw, 1500, glide_ft(approach, 1500), lateral=300.0)
    ctx.set_reference_path("OWN", airport.pattern_path("26", own, rules))
    pilot = PlannerPilot("OWN", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead,
                         1.0, Landing(airport, rw, approach))
    step = pilot.step(0.0, own, lambda: Scene(0.0, Agent("OWN", own, "26"), ()))
    assert pilot.climbing_out and not step.hand_over
    assert step.targets.altitude > own.alt and step.targets.heading == pytest.approx(rw.heading)
    assert any(what.startswith("unstabilised: not established") for _, what in pilot.events)
    # aligned instead: the handover to the AUTO landing
    pilot2 = PlannerPilot("OWN", make_planner("sorts", ctx), ctx.primitives, ctx.params.executor_lead,
                          1.0, Landing(airport, rw, approach))
    ok = replace(own, east=float(rw.from_runway(-1500, 0.0)[0]), north=float(rw.from_runway(-1500, 0.0)[1]))
    assert pilot2.step(0.0, ok, lambda: Scene(0.0, Agent("OWN", ok, "26"), ())).hand_over
