"""The runway-frame social model: one model for every airport file. A
right-hand pattern is the mirror image of a left-hand one, so the features
of a scene and of its mirror image at the mirrored airport are the same,
and the model's distributions are each other's mirror images; a
version-1 (KBTP) file still flies at KBTP and is refused elsewhere."""
import math

import numpy as np
import pytest
import torch

from companion import units
from companion.airspace.airport import load_airport
from companion.config import params_path
from companion.sorts import (FeatureLayout, LearnedSocial, SocialModelError, SocialNet, encode_features,
                             mirror_rows, pattern_sides, save_weights)
from companion.types import Agent, AircraftState, Scene

KPAO = params_path("airports", "kpao.toml")      # 13 left traffic, 31 right
V1 = params_path("social", "pattern-v1.npz")


def mirrored_airport(tmp_path, source=KPAO):
    """The airport mirrored east-west about its reference meridian, every
    traffic side swapped: 31's right-hand pattern becomes a left-hand one."""
    text = source.read_text()
    ap = load_airport(source)
    lon0 = ap.frame.lon0_deg
    out = []
    for line in text.splitlines():
        key = line.split("=")[0].strip()
        if key == "threshold_lon_deg":
            line = f"threshold_lon_deg = {2 * lon0 - float(line.split('=')[1]):.10f}"
        elif key == "reference_lon_deg":
            line = f"reference_lon_deg = {lon0:.10f}"
        elif key == "heading_deg_true":
            line = f"heading_deg_true = {(360 - float(line.split('=')[1])) % 360:.1f}"
        elif key == "pattern":
            line = 'pattern = "left"' if "right" in line else 'pattern = "right"'
        out.append(line)
    if "reference_lon_deg" not in text:
        out.insert(1, f"reference_lat_deg = {ap.frame.lat0_deg:.10f}\nreference_lon_deg = {lon0:.10f}")
    path = tmp_path / "mirrored.toml"
    path.write_text("\n".join(out) + "\n")
    return path


def scene_tracks(airport, rng, n=3):
    """n aircraft around the field: straight and turning 1-Hz tracks."""
    t = np.arange(21)[:, None]
    tracks = []
    for _ in range(n):
        e0, n0 = rng.uniform(-5000, 5000, 2)
        h0, rate = rng.uniform(0, 2 * math.pi), rng.uniform(-0.05, 0.05)
        h = h0 + rate * t[:, 0]
        tracks.append(np.column_stack([e0 + np.cumsum(45 * np.sin(h)), n0 + np.cumsum(45 * np.cos(h)),
                                       airport.field_elevation + 300 + rng.uniform(0, 300) - 2 * t[:, 0]]))
    return np.stack(tracks)


def flip(tracks):
    out = tracks.copy()
    out[..., 0] *= -1
    return out


@pytest.fixture(scope="module")
def random_v2(tmp_path_factory, params, airport):
    """A runway-frame weights file of an untrained network (its outputs need no meaning here)."""
    torch.manual_seed(0)
    layout = FeatureLayout.for_airport(airport)
    net = SocialNet(layout.ego_dim, layout.nbr_dim, params.primitives.size)
    path = tmp_path_factory.mktemp("w") / "v2.npz"
    save_weights(path, net, layout, params.primitives, ["KBTP"], {})
    return path


def test_a_scene_and_its_mirror_image_at_the_mirrored_airport_have_the_same_features(tmp_path):
    a = load_airport(KPAO)
    b = load_airport(mirrored_airport(tmp_path))
    la, lb = FeatureLayout.for_airport(a), FeatureLayout.for_airport(b)
    rng = np.random.default_rng(7)
    for _ in range(30):
        tracks = scene_tracks(a, rng)
        goals = rng.integers(0, len(la.runways), len(tracks))      # landing (leaving has no side to mirror)
        wind = rng.normal(0, 5, 2)
        fa = encode_features(la, a, tracks, goals, wind)
        fb = encode_features(lb, b, flip(tracks), goals, (-wind[0], wind[1]))
        for x, y in zip(fa, fb, strict=True):
            np.testing.assert_allclose(x, y, atol=2e-5)
        # landing on 31 (right traffic) here is landing on 31 (left traffic) there: mirrored at KPAO only
        sides = pattern_sides(la, a, goals)
        assert list(sides) == [-1.0 if g < 2 and a.runways[g].ident == "31" else 1.0 for g in goals]


def test_the_model_s_distributions_at_the_mirrored_airport_are_the_mirror_images(tmp_path, random_v2, params):
    a = load_airport(KPAO)
    b = load_airport(mirrored_airport(tmp_path))
    sa, sb = LearnedSocial(random_v2, a, params.primitives), LearnedSocial(random_v2, b, params.primitives)
    rng = np.random.default_rng(11)
    mirror = params.primitives.mirror
    for goal, image in (("13", "13"), ("31", "31")):
        tracks = scene_tracks(a, rng, 2)

        def agents(tr, g):
            return [Agent(f"a{i}", AircraftState(0.0, *t[-1], 0.0, 50.0), g, t[:-1]) for i, t in enumerate(tr)]
        pa = sa.action_distributions(Scene(0.0, *_split(agents(tracks, goal)), (3.0, 1.0)), [0, 1])
        pb = sb.action_distributions(Scene(0.0, *_split(agents(flip(tracks), image)), (-3.0, 1.0)), [0, 1])
        np.testing.assert_allclose(pb, pa[:, mirror], rtol=1e-4, atol=1e-7)


def _split(agents):
    return agents[0], tuple(agents[1:])


def test_mirroring_rows_twice_gives_them_back(params):
    p = np.random.default_rng(0).random((4, params.primitives.size))
    sides = np.array([1.0, -1.0, -1.0, 1.0])
    once = mirror_rows(p, sides, params.primitives.mirror)
    assert np.array_equal(once[[0, 3]], p[[0, 3]]) and not np.array_equal(once[1], p[1])
    assert np.array_equal(mirror_rows(once, sides, params.primitives.mirror), p)
    m = params.primitives.mirror
    assert np.allclose(params.primitives.bank[m], -params.primitives.bank)
    assert np.array_equal(params.primitives.airspeed[m], params.primitives.airspeed)


def test_a_runway_frame_model_flies_at_an_airport_it_was_not_trained_at(random_v2, params):
    for name in ("kpao", "kded", "k38d", "k12n", "k00v"):
        ap = load_airport(params_path("airports", f"{name}.toml"))
        social = LearnedSocial(random_v2, ap, params.primitives)
        rw = ap.runways[0]
        e, n = rw.from_runway(-3000.0, 0.0)
        s = AircraftState(0.0, float(e), float(n), ap.field_elevation + 300, rw.heading, units.kt_to_mps(70))
        p = social.action_distributions(Scene(0.0, Agent("a", s, rw.ident), ()), [0])
        assert p.shape == (1, params.primitives.size) and np.isclose(p.sum(), 1.0)


def test_a_kbtp_only_model_is_refused_elsewhere_with_the_reason(params):
    with pytest.raises(SocialModelError, match="trained for KBTP, not KPAO .*runway-frame model flies anywhere"):
        LearnedSocial(V1, load_airport(KPAO), params.primitives)
