"""The separation monitor (companion.autonomy.monitor.SeparationMonitor): every
pair, every interval solved for its closest approach, counted per aircraft."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.autonomy.monitor import SeparationMonitor
from companion.rules.separation import SeparationVolume

LOS = SeparationVolume("los", 500.0)                       # horizontal only
NMAC = SeparationVolume("nmac", 150.0, 30.0)               # 150 m horizontal, 30 m half-height


def p(east, north, alt=600.0):
    return np.array([east, north, alt], dtype=float)


def monitor(*volumes) -> SeparationMonitor:
    return SeparationMonitor(volumes or (LOS, NMAC))


def crossing(alt_a=600.0, alt_b=600.0):
    """Two aircraft crossing at the origin between two samples 1414 m apart:
    (start positions, end positions)."""
    start = {"A": p(-1000.0, 0.0, alt_a), "B": p(0.0, -1000.0, alt_b)}
    end = {"A": p(1000.0, 0.0, alt_a), "B": p(0.0, 1000.0, alt_b)}
    return start, end


def fly(m, pairs_apart, t0=1.0):
    """Update the monitor once a second with A at the origin and B `d` metres east."""
    for k, d in enumerate(pairs_apart):
        m.update(t0 + k, {"A": p(0.0, 0.0), "B": p(d, 0.0)})


# -- between samples ------------------------------------------------------------------------

def test_a_crossing_between_samples_is_caught():
    m = monitor()
    start, end = crossing()
    m.start(start)
    checks = m.update(1.0, end)
    assert len(checks) == 1
    c = checks[0]
    assert (c.a, c.b) == ("A", "B")
    assert c.violated == frozenset({"los", "nmac"})
    assert c.distance == pytest.approx(0.0, abs=1e-6)
    assert c.t == 1.0


def test_min_separation_is_the_closest_approach_inside_the_interval():
    m = monitor()
    m.start({"A": p(-1000.0, 0.0), "B": p(0.0, -1000.0 + 200.0)})
    m.update(1.0, {"A": p(1000.0, 0.0), "B": p(0.0, 1000.0 + 200.0)})
    # the relative position runs from (-1000, 800) to (1000, -1200): closest 200 / sqrt(2)
    assert m.min_separation["A"] == pytest.approx(200.0 / math.sqrt(2.0), rel=1e-9)
    assert m.closest("B") == pytest.approx(200.0 / math.sqrt(2.0), rel=1e-9)


def test_min_separation_is_kept_per_aircraft():
    m = monitor()
    m.update(1.0, {"A": p(0.0, 0.0), "B": p(800.0, 0.0), "C": p(0.0, 3000.0)})
    m.update(2.0, {"A": p(0.0, 0.0), "B": p(1200.0, 0.0), "C": p(0.0, 2500.0)})
    assert m.min_separation["A"] == pytest.approx(800.0)
    assert m.min_separation["B"] == pytest.approx(800.0)
    assert m.min_separation["C"] == pytest.approx(2500.0)     # nearest to A, at 2 s
    assert m.closest("nobody") is None


def test_a_pair_outside_every_volume_returns_no_check():
    m = monitor()
    assert m.update(1.0, {"A": p(0.0, 0.0), "B": p(2000.0, 0.0)}) == []
    assert m.ever == {} and m.first_loss == {}
    assert not m.entered("A", "los")


# -- what is recorded ----------------------------------------------------------------------

def test_ever_and_entered_name_the_volumes_an_aircraft_entered():
    m = monitor()
    m.update(1.0, {"A": p(0.0, 0.0), "B": p(300.0, 0.0), "C": p(5000.0, 0.0)})
    assert m.ever["A"] == {"los"} and m.ever["B"] == {"los"}
    assert m.entered("A", "los") and m.entered("B", "los")
    assert not m.entered("A", "nmac")
    assert not m.entered("C", "los")


def test_seconds_count_the_intervals_inside_per_aircraft_and_volume():
    m = monitor()
    fly(m, [300.0, 300.0, 100.0, 2000.0, 2000.0])
    # inside los: the first update (at 300 m), 2, 3 (300 -> 100 m) and 4 (100 -> 2000 m: starts inside)
    assert m.seconds[("A", "los")] == 4
    assert m.seconds[("B", "los")] == 4
    assert m.seconds[("A", "nmac")] == 2      # the intervals that reach 100 m
    assert m.pair_intervals["los"] == 4


def test_seconds_count_one_interval_once_with_two_intruders():
    m = monitor(LOS)
    for t in (1.0, 2.0, 3.0):
        m.update(t, {"A": p(0.0, 0.0), "B": p(300.0, 0.0), "C": p(-300.0, 0.0)})
    assert m.seconds[("A", "los")] == 3


def test_encounters_count_distinct_entries():
    m = monitor(LOS)
    # in, in, (leaving), out, (coming back), in: two entries
    fly(m, [300.0, 300.0, 2000.0, 2000.0, 2000.0, 300.0, 300.0])
    assert m.encounters["los"] == 2
    assert m.pairs["los"] == {("A", "B")}


def test_one_long_encounter_is_one_entry():
    m = monitor(LOS)
    fly(m, [300.0] * 6)
    assert m.encounters["los"] == 1
    assert m.pair_intervals["los"] == 6


def test_first_loss_records_the_first_time_and_midpoint():
    m = monitor(LOS)
    m.update(1.0, {"A": p(0.0, 0.0), "B": p(3000.0, 0.0)})
    m.update(2.0, {"A": p(0.0, 0.0), "B": p(100.0, 40.0)})
    m.update(3.0, {"A": p(0.0, 0.0), "B": p(200.0, 0.0)})
    first = {"t": 2.0, "at": [50.0, 20.0, 600.0]}
    assert m.first_loss["A"]["los"] == first
    assert m.first_loss["B"]["los"] == first


def test_first_loss_is_per_aircraft():
    m = monitor(LOS)
    m.update(1.0, {"A": p(0.0, 0.0), "B": p(300.0, 0.0), "C": p(9000.0, 0.0)})
    m.update(2.0, {"A": p(0.0, 0.0), "B": p(3000.0, 0.0), "C": p(3300.0, 0.0)})   # B meets C
    assert m.first_loss["A"]["los"]["t"] == 1.0
    assert m.first_loss["B"]["los"]["t"] == 1.0
    assert m.first_loss["C"]["los"] == {"t": 2.0, "at": [3150.0, 0.0, 600.0]}


# -- vertical volumes -------------------------------------------------------------------

def test_a_vertical_volume_is_not_entered_by_aircraft_300m_apart_vertically():
    m = monitor()
    start, end = crossing(alt_a=600.0, alt_b=900.0)
    m.start(start)
    (check,) = m.update(1.0, end)
    assert check.violated == frozenset({"los"})       # horizontal only: still a loss
    assert m.entered("A", "los") and not m.entered("A", "nmac")
    assert m.encounters["nmac"] == 0


def test_a_vertical_volume_is_entered_by_aircraft_10m_apart_vertically():
    m = monitor()
    start, end = crossing(alt_a=600.0, alt_b=610.0)
    m.start(start)
    m.update(1.0, end)
    assert m.entered("A", "nmac") and m.entered("B", "nmac")


def test_a_climb_through_the_other_aircraft_level_is_caught_between_samples():
    m = monitor(NMAC)
    # B climbs 200 m while crossing: level with A (600 m) exactly when over it
    m.start({"A": p(-1000.0, 0.0, 600.0), "B": p(0.0, -1000.0, 500.0)})
    m.update(1.0, {"A": p(1000.0, 0.0, 600.0), "B": p(0.0, 1000.0, 700.0)})
    assert m.entered("A", "nmac")


# -- where intervals start ------------------------------------------------------------------

def test_start_sets_where_the_first_interval_begins():
    start, end = crossing()
    with_start = monitor()
    with_start.start(start)
    assert with_start.update(1.0, end) != []
    without = monitor()                     # the first update is where they are: 1414 m apart
    assert without.update(1.0, end) == []
    assert without.min_separation["A"] == pytest.approx(math.hypot(1000.0, 1000.0))


def test_an_aircraft_new_to_the_monitor_starts_where_it_is_now():
    m = monitor()
    m.start({"A": p(-1000.0, 0.0)})
    # B appears at the end of the interval, 1000 m north of the crossing point A passes
    checks = m.update(1.0, {"A": p(1000.0, 0.0), "B": p(0.0, 1000.0)})
    assert checks == []
    assert m.min_separation["B"] == pytest.approx(1000.0)
