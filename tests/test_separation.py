"""Separation at equal times between sampled tracks."""
import math

import numpy as np

from companion.rules.separation import SeparationVolume, min_horizontal_distance, violates

H300 = SeparationVolume("h", 300.0)


def line(p0, v, n=21, dt=1.0, z=500.0, vz=0.0):
    t = np.arange(n) * dt
    return np.stack([p0[0] + v[0] * t, p0[1] + v[1] * t, z + vz * t], axis=-1)


def test_a_crossing_between_samples_is_caught():
    # head-on at 120 m/s closure: the samples straddle the closest point 100 m apart laterally
    a = line((0.0, 0.0), (60.0, 0.0), n=3, dt=1.0)
    b = line((150.0, 100.0), (-60.0, 0.0), n=3, dt=1.0)
    samples = np.hypot(*(a - b)[:, :2].T)
    assert samples.min() > 100.0
    assert min_horizontal_distance(a, b) == np.float64(100.0)
    assert violates(a, b, SeparationVolume("h", 120.0))
    assert not violates(a, b, SeparationVolume("h", 90.0))


def test_vertical_separation_counts_only_when_the_volume_has_a_height():
    a = line((0.0, 0.0), (50.0, 0.0), z=500.0)
    b = line((1000.0, 0.0), (-50.0, 0.0), z=700.0)
    assert violates(a, b, H300)                                       # horizontal only
    assert not violates(a, b, SeparationVolume("3d", 300.0, 150.0))   # 200 m apart vertically
    assert violates(a, b, SeparationVolume("3d", 300.0, 250.0))


def test_climbing_through_the_other_aircraft_level():
    a = line((0.0, 0.0), (0.0, 0.0), z=400.0, vz=5.0)     # climbs 400 -> 500 m
    b = line((100.0, 0.0), (0.0, 0.0), z=480.0)
    assert violates(a, b, SeparationVolume("3d", 150.0, 10.0))


def test_broadcasting_over_many_primitives_and_tracks():
    rng = np.random.default_rng(3)
    many = np.stack([line((rng.uniform(-3000, 3000), rng.uniform(-3000, 3000)),
                          (rng.uniform(-60, 60), rng.uniform(-60, 60))) for _ in range(40)])
    others = many[:7]
    fast = violates(many[:, None], others[None], H300)
    slow = np.array([[violates(m, o, H300) for o in others] for m in many])
    assert fast.shape == (40, 7) and np.array_equal(fast, slow)
    assert fast[np.arange(7), np.arange(7)].all()     # a track violates with itself


def test_far_apart_tracks_never_violate():
    a = line((0.0, 0.0), (50.0, 0.0))
    b = line((0.0, 5000.0), (50.0, 0.0))
    assert not violates(a, b, H300)
    assert math.isclose(float(min_horizontal_distance(a, b)), 5000.0)
