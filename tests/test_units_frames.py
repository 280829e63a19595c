"""Units and frames: conversions and round trips."""
import math

import numpy as np
import pytest

from companion import units
from companion.geo import LocalFrame, RunwayFrame, wind_vector


def test_aviation_units():
    assert units.ft_to_m(1000) == pytest.approx(304.8)
    assert units.kt_to_mps(100) == pytest.approx(51.4444, abs=1e-4)
    assert units.fpm_to_mps(196.850394) == pytest.approx(1.0, abs=1e-6)
    assert units.nm_to_m(1) == 1852.0
    for f, g, x in ((units.ft_to_m, units.m_to_ft, 1234.5), (units.kt_to_mps, units.mps_to_kt, 87.0),
                    (units.fpm_to_mps, units.mps_to_fpm, -750.0), (units.nm_to_m, units.m_to_nm, 0.75)):
        assert g(f(x)) == pytest.approx(x)


def test_angle_wrapping():
    assert units.wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert units.wrap_2pi(-math.pi / 2) == pytest.approx(3 * math.pi / 2)
    assert units.heading_deg(-math.pi / 2) == pytest.approx(270.0)


def test_geodetic_local_round_trip_is_millimetre_exact():
    frame = LocalFrame(40.7766, -79.9510, 380.0)
    rng = np.random.default_rng(0)
    east = rng.uniform(-15000, 15000, 50)
    north = rng.uniform(-15000, 15000, 50)
    alt = rng.uniform(300, 2500, 50)
    lat, lon, alt2 = frame.to_geodetic(east, north, alt)
    e2, n2, a3 = frame.to_local(lat, lon, alt2)
    assert np.max(np.abs(e2 - east)) < 1e-3
    assert np.max(np.abs(n2 - north)) < 1e-3
    assert np.allclose(a3, alt)


def test_one_point_in_floats_converts_as_the_array_path_does():
    """The SITL's per-tick scalar path and pymap3d's array path agree, out to
    50 km and at any altitude, and are each other's inverse."""
    frame = LocalFrame(40.7766, -79.9510, 380.0)
    rng = np.random.default_rng(1)
    east, north = rng.uniform(-50000, 50000, (2, 40))
    alt = rng.uniform(0, 5000, 40)
    lat, lon, _ = frame.to_geodetic(east, north, alt)
    for i in range(len(east)):
        one = frame.to_geodetic(float(east[i]), float(north[i]), float(alt[i]))
        assert all(isinstance(x, float) for x in one)
        assert one[0] == pytest.approx(lat[i], abs=1e-9) and one[1] == pytest.approx(lon[i], abs=1e-9)
        assert one[2] == alt[i]
        e, n, _ = frame.to_local(one[0], one[1], one[2])
        assert abs(e - east[i]) < 1e-3 and abs(n - north[i]) < 1e-3
    with pytest.raises(ValueError, match="finite"):
        frame.to_geodetic(float("nan"), 0.0, 100.0)


def test_local_frame_axes_point_east_and_north():
    frame = LocalFrame(40.0, -80.0, 0.0)
    lat, lon, _ = frame.to_geodetic(1000.0, 0.0, 0.0)
    assert lon > -80.0 and lat == pytest.approx(40.0, abs=1e-4)
    lat, lon, _ = frame.to_geodetic(0.0, 1000.0, 0.0)
    assert lat > 40.0 and lon == pytest.approx(-80.0, abs=1e-6)


def test_non_finite_coordinates_are_refused():
    frame = LocalFrame(40.0, -80.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        frame.to_local(float("nan"), -80.0, 100.0)


def test_trajair_runway_frame_round_trip_and_axes():
    rf = RunwayFrame(-700.0, -230.0, math.radians(72.0))
    x, y, z = rf.from_local(np.array([-700.0]), np.array([-230.0]), np.array([380.0]))
    assert x[0] == pytest.approx(0.0) and y[0] == pytest.approx(0.0) and z[0] == pytest.approx(0.38)
    # 1 km along +x is 1 km along bearing 072; +y is 90 deg to the left (bearing 342)
    e, n, _ = rf.to_local(np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.4, 0.4]))
    assert e[0] - (-700) == pytest.approx(1000 * math.sin(math.radians(72)))
    assert n[1] - (-230) == pytest.approx(1000 * math.cos(math.radians(342)))
    pts = np.random.default_rng(1).uniform(-5, 5, (20, 3))
    back = rf.from_local(*rf.to_local(pts[:, 0], pts[:, 1], pts[:, 2]))
    assert np.allclose(np.stack(back, -1), pts)


def test_wind_vector_uses_the_from_convention():
    we, wn = wind_vector(math.radians(270.0), 10.0)   # a west wind blows toward the east
    assert we == pytest.approx(10.0) and wn == pytest.approx(0.0, abs=1e-9)


def test_true_and_equivalent_airspeed_by_the_isa():
    from companion.units import density_ratio, eas_to_tas, tas_to_eas
    assert density_ratio(0.0) == pytest.approx(1.0)
    assert density_ratio(3048.0) == pytest.approx(0.7386, abs=2e-4)        # 10,000 ft: 0.7386 (ISA table)
    assert tas_to_eas(50.0, 0.0) == pytest.approx(50.0)
    assert tas_to_eas(50.0, 3048.0) == pytest.approx(50.0 * math.sqrt(0.7386), rel=2e-4)
    assert eas_to_tas(tas_to_eas(61.7, 1200.0), 1200.0) == pytest.approx(61.7)
