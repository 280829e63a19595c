"""The self-play spawn ring: crowded rings draw, impossible ones are refused."""
import math

import numpy as np
import pytest

from companion.airspace.arrivals import ring_bearings


def _min_gap(bearings):
    b = np.sort(bearings)
    return float(np.diff(np.concatenate([b, b[:1] + 2 * math.pi])).min())


@pytest.mark.parametrize("n", [2, 5, 9, 12])
def test_ring_bearings_keep_their_separation(n):
    sep = math.radians(30)
    for episode in range(20):
        b = ring_bearings(np.random.default_rng([3, episode]), n, sep)
        assert len(b) == n
        assert _min_gap(b) >= sep - 1e-9
        assert all(0 <= x < 2 * math.pi for x in b)


def test_ring_bearings_refuse_a_ring_too_small():
    with pytest.raises(ValueError, match="at most 12 fit"):
        ring_bearings(np.random.default_rng(0), 13, math.radians(30))


def test_ring_bearings_unchanged_for_small_rings():
    # the first draw that fits is kept, so existing seeds keep their spawns
    rng = np.random.default_rng([7, 0])
    b = np.sort(rng.uniform(0, 2 * math.pi, 2))
    expect = [float(x) for x in rng.permutation(b)]
    assert ring_bearings(np.random.default_rng([7, 0]), 2, math.radians(30)) == expect
