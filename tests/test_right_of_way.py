"""14 CFR 91.113 applied to made-up encounters, one per rule."""
import math

from companion.airspace.airport import load_airport
from companion.rules.right_of_way import judge, on_final
from companion.types import AircraftState

AP = load_airport()
RW = AP.runways[0]


def state(e, n, alt, heading_deg):
    return AircraftState(0.0, e, n, alt, math.radians(heading_deg), 45.0)


def on_runway_axis(u, v=0.0):
    e, n = RW.from_runway(u, v)
    return float(e), float(n)


def test_the_aircraft_on_final_has_the_right_of_way():
    e, n = on_runway_axis(-1500)
    final = AircraftState(0.0, e, n, AP.field_elevation + 150, RW.heading, 35.0)
    e2, n2 = on_runway_axis(-1500, 400)
    base = AircraftState(0.0, e2, n2, AP.field_elevation + 100, RW.heading - math.pi / 2, 35.0)
    assert on_final(final, RW) and not on_final(base, RW)
    v = judge("F", final, RW, "B", base, RW)
    assert v.gives_way == ("B",) and v.rule == "final approach"   # though B is lower


def test_the_higher_of_two_arrivals_gives_way():
    v = judge("HI", state(5000, 5000, 900, 0), RW, "LO", state(5100, 5000, 700, 90), RW)
    assert v.gives_way == ("HI",) and v.rule == "lower on approach"


def test_converging_the_one_with_the_other_on_its_right_gives_way():
    # A flies north, B is to A's right (east) flying west: A sees B on its right
    a, b = state(5000, 5000, 800, 0), state(5300, 5300, 810, 270)
    v = judge("A", a, RW, "B", b, RW)
    assert v.gives_way == ("A",) and v.rule == "converging"
    assert judge("B", b, RW, "A", a, RW).gives_way == ("A",)


def test_head_on_both_give_way_and_overtaking_the_overtaker_does():
    v = judge("A", state(5000, 5000, 800, 0), RW, "B", state(5000, 5500, 800, 180), RW)
    assert set(v.gives_way) == {"A", "B"} and v.rule == "head-on"
    v = judge("BEHIND", state(5000, 5000, 800, 0), RW, "AHEAD", state(5000, 5300, 800, 5), RW)
    assert v.gives_way == ("BEHIND",) and v.rule == "overtaking"
    v = judge("AHEAD", state(5000, 5300, 800, 5), RW, "BEHIND", state(5000, 5000, 800, 0), RW)
    assert v.gives_way == ("BEHIND",)


def test_diverging_nobody_gives_way():
    v = judge("A", state(5000, 5000, 800, 270), RW, "B", state(5300, 5000, 800, 90), RW)
    assert v.gives_way == () and v.rule == "diverging"
