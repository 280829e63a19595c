"""Motion primitives and the kinematic aircraft that flies them."""
import math

import numpy as np
import pytest

from companion import units
from companion.sorts.primitives import PrimitiveExecutor
from companion.types import AircraftState
from sitl.vehicle.kinematic import KinematicAircraft


def test_the_paper_grid_of_252(params):
    p = params.primitives
    assert p.size == 252
    assert sorted(set(np.round(units.mps_to_kt(p.airspeed), 6))) == [60, 80, 100, 120]
    assert sorted(set(np.round(np.degrees(p.bank), 6))) == [-30, -15, -7, -2, 0, 2, 7, 15, 30]
    assert sorted(set(np.round(units.mps_to_fpm(p.climb_rate), 6))) == [-1000, -500, -250, 0, 250, 500, 1000]
    assert p.duration == 20 and len(p.times) == 20 and p.times[-1] == 20


def test_end_points_match_the_analytic_coordinated_turn(params):
    p = params.primitives
    start_heading = math.radians(40.0)
    pos, hdg = p.rollout(100.0, -50.0, 700.0, start_heading)
    assert pos.shape == (1, 252, 21, 3) and hdg.shape == (1, 252, 21)
    for a in range(p.size):
        v, phi, w = p.airspeed[a], p.bank[a], p.climb_rate[a]
        vh = math.sqrt(v * v - w * w)
        t = 20.0
        if phi == 0:
            de, dn = vh * t * math.sin(start_heading), vh * t * math.cos(start_heading)
            dpsi = 0.0
        else:
            omega = units.G * math.tan(phi) / vh
            r = vh / omega
            # centre of the turn circle lies to the right (omega > 0) of the track
            ce = 100.0 + r * math.cos(start_heading)
            cn = -50.0 - r * math.sin(start_heading)
            dpsi = omega * t
            ang = start_heading + dpsi
            de = ce - r * math.cos(ang) - 100.0
            dn = cn + r * math.sin(ang) + 50.0
        assert pos[0, a, -1, 0] - 100.0 == pytest.approx(de, abs=1e-6)
        assert pos[0, a, -1, 1] + 50.0 == pytest.approx(dn, abs=1e-6)
        assert pos[0, a, -1, 2] - 700.0 == pytest.approx(w * t, abs=1e-9)
        assert hdg[0, a, -1] - start_heading == pytest.approx(dpsi, abs=1e-12)


def test_positive_bank_turns_right(params):
    p = params.primitives
    a = p.nearest(units.kt_to_mps(80), math.radians(30), 0.0)
    pos, _ = p.rollout(0.0, 0.0, 500.0, 0.0)          # heading north
    assert pos[0, a, 5, 0] > 0                           # drifts east: a right turn


def test_batch_rollout_matches_single_rollouts(params):
    p = params.primitives
    e = np.array([0.0, 500.0, -300.0])
    n = np.array([0.0, 100.0, 2000.0])
    z = np.array([600.0, 700.0, 800.0])
    h = np.array([0.1, 2.0, 4.0])
    batch, _ = p.rollout(e, n, z, h, (3.0, -2.0))
    for i in range(3):
        single, _ = p.rollout(e[i], n[i], z[i], h[i], (3.0, -2.0))
        assert np.allclose(batch[i], single[0])


@pytest.mark.parametrize("wind", [(0.0, 0.0), (4.0, -3.0)])
def test_kinematic_aircraft_flies_a_planned_primitive_exactly(params, wind):
    p = params.primitives
    start = AircraftState(0.0, 0.0, 0.0, 800.0, math.radians(300), units.kt_to_mps(100))
    ex = PrimitiveExecutor(p, params.executor_lead)
    for a in (p.nearest(units.kt_to_mps(60), math.radians(30), units.fpm_to_mps(-1000)),
              p.nearest(units.kt_to_mps(120), math.radians(-15), units.fpm_to_mps(500)),
              p.nearest(units.kt_to_mps(80), 0.0, 0.0)):
        ac = KinematicAircraft(start)
        ex.start(a, start)
        t = 0.0
        while t < p.duration - 1e-9:
            ac.set_targets(ex.targets(t))
            ac.step(1.0, wind)
            t += 1.0
        planned, _ = p.rollout(start.east, start.north, start.alt, start.heading, wind)
        assert np.allclose(ac.state.position, planned[0, a, -1], atol=1e-6), p.describe(a)


def test_executor_refuses_an_unknown_primitive(params):
    ex = PrimitiveExecutor(params.primitives)
    with pytest.raises(ValueError, match="out of range"):
        ex.start(999, AircraftState(0, 0, 0, 500, 0, 50))
