"""The 1-Hz track history (companion.autonomy.scene.TrackHistory) and the
scene of one decision (build_scene)."""
from __future__ import annotations

import math

import numpy as np

from companion.autonomy.scene import build_scene
from companion.track import HISTORY_PERIOD_S, HISTORY_SPAN_S, TrackHistory
from companion.types import Agent, AircraftState

VELOCITY = np.array([30.0, -40.0, 2.0])     # m/s
START = np.array([1000.0, 2000.0, 600.0])


def straight(t):
    """Where an aircraft flying straight at VELOCITY is at time t."""
    return START + VELOCITY * t


def history_of(times, where=straight, **kw) -> TrackHistory:
    h = TrackHistory(**kw)
    for t in times:
        h.add(t, where(t))
    return h


def expected_instants(now, first_sample, period=HISTORY_PERIOD_S, span=HISTORY_SPAN_S):
    """now - span, ..., now - period, now: the instants at or after the first sample."""
    n = int(round(span / period))
    times = [now - period * k for k in range(n, 0, -1)]
    return [t for t in times if t >= first_sample - 1e-9] + [now]


def agent(ident, east, north):
    return Agent(ident, AircraftState(0.0, east, north, 600.0, 0.0, 50.0), "08")


# -- samples on whole seconds -----------------------------------------------------------

def test_whole_second_samples_come_back_exactly_from_samples():
    h = history_of(range(0, 11))
    np.testing.assert_array_equal(h.samples(), np.array([straight(t) for t in range(0, 11)]))
    assert len(h) == 11
    assert h.last_time == 10.0


def test_whole_second_samples_come_back_exactly_from_resampled():
    h = history_of(range(0, 21))
    out = h.resampled(20.0, straight(20))
    np.testing.assert_array_equal(out, np.array([straight(t) for t in range(0, 21)]))


def test_at_most_span_over_period_plus_one_whole_second_samples_are_kept():
    h = history_of(range(0, 60))
    assert len(h) == int(round(HISTORY_SPAN_S / HISTORY_PERIOD_S)) + 1
    np.testing.assert_array_equal(h.samples(), np.array([straight(t) for t in range(39, 60)]))


def test_a_shorter_span_and_period_are_honoured():
    h = history_of([0.5 * k for k in range(40)], period_s=0.5, span_s=5.0)
    assert len(h) == 11
    np.testing.assert_allclose(h.samples()[0], straight(14.5))


def test_a_young_track_resamples_only_the_instants_it_covers():
    h = history_of(range(5, 11))
    out = h.resampled(10.0, straight(10))
    np.testing.assert_array_equal(out, np.array([straight(t) for t in range(5, 11)]))


def test_an_empty_history_resamples_to_the_position_now():
    out = TrackHistory().resampled(3.0, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(out, [[1.0, 2.0, 3.0]])
    assert TrackHistory().samples().shape == (0, 3)
    assert TrackHistory().last_time is None


# -- irregular samples -------------------------------------------------------------------

def test_10hz_samples_are_interpolated_at_the_1hz_instants_ending_now():
    h = history_of([k / 10 for k in range(0, 301)])          # 0 .. 30 s at 10 Hz
    now = 30.05
    out = h.resampled(now, straight(now))
    instants = expected_instants(now, 0.0)
    assert len(out) == 21
    np.testing.assert_allclose(out, np.array([straight(t) for t in instants]), atol=1e-6)


def test_10hz_samples_keep_the_whole_span_and_no_more():
    h = history_of([k / 10 for k in range(0, 301)])
    # the samples from 30 - 20 s on: interpolation needs them all, the older ones are gone
    assert len(h) == 201
    np.testing.assert_allclose(h.samples()[0], straight(10.0))
    np.testing.assert_allclose(h.samples()[-1], straight(30.0))


def test_samples_every_5s_are_interpolated_at_the_1hz_instants():
    h = history_of([0.0, 5.0, 10.0, 15.0, 20.0, 25.0])
    now = 27.0
    out = h.resampled(now, straight(now))
    instants = expected_instants(now, 0.0)
    assert len(out) == 21
    np.testing.assert_allclose(out, np.array([straight(t) for t in instants]), atol=1e-6)


def test_a_curved_track_is_interpolated_linearly_between_its_samples():
    def circle(t):
        a = 0.1 * t
        return np.array([1000.0 * math.sin(a), 1000.0 * math.cos(a), 500.0])
    h = history_of([0.0, 4.0, 8.0], where=circle)
    out = h.resampled(8.0, circle(8.0))
    # 2 s is halfway between the samples at 0 and 4 s: the chord's midpoint
    np.testing.assert_allclose(out[2], 0.5 * (circle(0.0) + circle(4.0)), atol=1e-9)
    np.testing.assert_allclose(out[-1], circle(8.0))


def test_instants_after_the_last_sample_lie_on_the_line_to_position_now():
    h = history_of([0.0, 5.0, 10.0])
    last = straight(10.0)
    now = 13.0
    position_now = last + np.array([90.0, 30.0, -6.0])       # not where straight flight would be
    out = h.resampled(now, position_now)
    assert len(out) == 14                                    # 0 .. 12 s and now
    for k, t in enumerate([11.0, 12.0]):
        f = (t - 10.0) / (now - 10.0)
        np.testing.assert_allclose(out[11 + k], last + f * (position_now - last), atol=1e-9)
    np.testing.assert_allclose(out[-1], position_now)


def test_resampled_ends_at_position_now_even_when_it_is_the_last_sample_time():
    h = history_of(range(0, 5))
    p = straight(4.0) + 1.0
    out = h.resampled(4.0, p)
    np.testing.assert_array_equal(out[-1], p)


# -- ordering ------------------------------------------------------------------------------

def test_an_out_of_order_sample_is_ignored():
    h = history_of([0.0, 1.0, 2.0])
    h.add(1.5, [9e3, 9e3, 9e3])
    h.add(0.5, [9e3, 9e3, 9e3])
    assert len(h) == 3
    assert h.last_time == 2.0
    np.testing.assert_array_equal(h.samples(), np.array([straight(t) for t in (0.0, 1.0, 2.0)]))


def test_a_repeated_instant_replaces_the_sample():
    h = history_of([0.0, 1.0, 2.0])
    h.add(2.0, [7.0, 8.0, 9.0])
    assert len(h) == 3
    np.testing.assert_array_equal(h.samples()[-1], [7.0, 8.0, 9.0])
    np.testing.assert_array_equal(h.samples()[1], straight(1.0))


# -- the scene -------------------------------------------------------------------------------

def test_build_scene_keeps_the_nearest_others_nearest_first():
    ego = agent("ego", 0.0, 0.0)
    others = [agent("far", 5000.0, 0.0), agent("near", 0.0, 300.0), agent("mid", -1000.0, -1000.0),
              agent("farther", 0.0, -8000.0)]
    scene = build_scene(12.0, ego, others, (3.0, -4.0), nearest=2)
    assert [a.id for a in scene.others] == ["near", "mid"]
    assert scene.ego is ego
    assert scene.time == 12.0
    assert scene.wind_en == (3.0, -4.0)


def test_build_scene_measures_nearness_from_the_ego():
    ego = agent("ego", 5000.0, 0.0)
    others = [agent("a", 0.0, 0.0), agent("b", 4900.0, 0.0), agent("c", 11000.0, 100.0)]
    scene = build_scene(0.0, ego, others, nearest=2)
    assert [a.id for a in scene.others] == ["b", "a"]


def test_build_scene_without_nearest_keeps_every_other_in_order():
    ego = agent("ego", 0.0, 0.0)
    others = [agent("far", 5000.0, 0.0), agent("near", 0.0, 300.0)]
    scene = build_scene(0.0, ego, iter(others))
    assert [a.id for a in scene.others] == ["far", "near"]
    assert scene.wind_en == (0.0, 0.0)
    assert scene.agents[0] is ego


def test_build_scene_puts_nearest_first_even_with_fewer_others_than_nearest():
    ego = agent("ego", 0.0, 0.0)
    others = [agent("far", 5000.0, 0.0), agent("near", 0.0, 300.0)]
    scene = build_scene(0.0, ego, others, nearest=4)
    assert [a.id for a in scene.others] == ["near", "far"]
