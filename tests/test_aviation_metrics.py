"""The metrics aviation uses beside the paper's LoS: well clear (DO-365),
time in violation, the closest pair, and a flight's efficiency."""
import math

import numpy as np

from companion.autonomy.monitor import SeparationMonitor
from companion.units import ft_to_m, nm_to_m
from companion.rules.well_clear import EN_ROUTE, TERMINAL, in_terminal_area, violation
from sitl.experiments.metrics import count_orbits, track_length


def test_terminal_well_clear_is_a_cylinder_of_1500_ft_and_450_ft():
    v0 = np.zeros(3)
    assert violation(np.array([ft_to_m(1400), 0, ft_to_m(400)]), v0, TERMINAL)
    assert not violation(np.array([ft_to_m(1600), 0, 0]), v0, TERMINAL)
    assert not violation(np.array([0, ft_to_m(100), ft_to_m(500)]), v0, TERMINAL)
    # no time term in the terminal area: a fast closing pair outside the cylinder is clear
    assert not violation(np.array([ft_to_m(2000), 0, 0]), np.array([-100.0, 0, 0]), TERMINAL)


def test_en_route_well_clear_counts_tau_mod():
    # 3 km apart, closing head-on at 100 m/s: tau_mod = (DMOD^2 - r^2)/(r.v) ~ 27 s < 35 s
    s = np.array([3000.0, 0, 0])
    closing, opening = np.array([-100.0, 0, 0]), np.array([100.0, 0, 0])
    assert violation(s, closing, EN_ROUTE)
    assert not violation(s, opening, EN_ROUTE)
    # the same closure but passing 2 km abeam: the miss distance is beyond 0.66 nmi
    assert not violation(np.array([3000.0, 2000.0, 0]), closing, EN_ROUTE)
    # slow closure: tau_mod beyond 35 s
    assert not violation(s, np.array([-20.0, 0, 0]), EN_ROUTE)
    # inside DMOD at any closure
    assert violation(np.array([nm_to_m(0.6), 0, 0]), opening, EN_ROUTE)


def test_violation_broadcasts_over_samples():
    s = np.array([[100.0, 0, 0], [5000.0, 0, 0], [100.0, 0, 500.0]])
    assert violation(s, np.zeros((3, 3)), TERMINAL).tolist() == [True, False, False]


def test_terminal_area_is_4_2_nmi_and_2000_ft():
    assert in_terminal_area(nm_to_m(4.0), 0.0, ft_to_m(1500))
    assert not in_terminal_area(nm_to_m(4.5), 0.0, ft_to_m(1500))
    assert not in_terminal_area(0.0, 0.0, ft_to_m(2500))


def _circle(turns: float, radius=600.0, dt=1.0, speed=40.0):
    n = int(turns * 2 * math.pi * radius / speed / dt)
    a = np.arange(n) * speed * dt / radius
    return np.stack([radius * np.sin(a), radius * np.cos(a), np.full(n, 300.0)], axis=1)


def test_a_360_is_counted_once_and_a_pattern_is_none():
    straight = np.stack([np.arange(200) * 40.0, np.zeros(200), np.zeros(200)], axis=1)
    assert count_orbits(straight) == 0
    assert count_orbits(_circle(1.05)) == 1
    assert count_orbits(_circle(2.1)) == 2
    # a pattern: 45-deg entry, downwind, base, final: 225 deg of turn, each leg a minute or more
    legs = [(math.radians(h), 60) for h in (135, 180, 270, 0)]
    p, pts = np.zeros(2), []
    for h, secs in legs:
        for _ in range(secs):
            p = p + 40.0 * np.array([math.sin(h), math.cos(h)])
            pts.append([*p, 300.0])
    assert count_orbits(np.array(pts)) == 0
    assert abs(track_length(np.array(pts)) - 239 * 40.0) < 1e-6    # 240 samples, 239 segments of 40 m


def test_monitor_keeps_each_pairs_closest_approach_and_the_time_inside():
    from companion.rules.separation import SeparationVolume
    m = SeparationMonitor((SeparationVolume("los", 200.0),))
    m.start({"A": np.array([0.0, 0, 0]), "B": np.array([1000.0, 0, 0]), "C": np.array([0.0, 5000, 0])})
    for t, xb in enumerate([600.0, 150.0, 100.0, 400.0], 1):
        m.update(t, {"A": np.array([0.0, 0, 0]), "B": np.array([xb, 0, 0]), "C": np.array([0.0, 5000, 0])})
    assert m.pair_closest[("A", "B")] == 100.0
    assert m.pair_closest[("A", "C")] == 5000.0
    assert m.time_inside("A", "los") == 3       # the intervals 600->150, 150->100 and 100->400
    assert m.time_inside("C", "los") == 0
