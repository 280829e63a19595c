"""The learned social module: outputs, weights refusals, training and evaluation."""
import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from companion import units
from companion.config import params_path
from companion.sorts import FeatureLayout
from companion.sorts import PrimitiveSet
from companion.sorts import LearnedSocial, SocialModelError, agent_track, load_weights
from companion.types import Agent, AircraftState, Scene

WEIGHTS = params_path("social", "pattern-v1.pt")


@pytest.fixture(scope="module")
def learned(airport, params):
    return LearnedSocial(WEIGHTS, airport, params.primitives)


def on_final(airport, ident="26", distance=2500.0, height_ft=500.0):
    rw = airport.runway(ident)
    e, n = rw.from_runway(-distance, 0.0)
    return AircraftState(0.0, float(e), float(n), airport.field_elevation + units.ft_to_m(height_ft),
                         rw.heading, units.kt_to_mps(70), -2.5, 0.0)


def test_distributions_over_the_primitives(learned, airport, params):
    a = Agent("a", on_final(airport), "26")
    b = Agent("b", on_final(airport, distance=6000.0, height_ft=1000.0), "26")
    p = learned.action_distributions(Scene(0.0, a, (b,)), [0, 1])
    assert p.shape == (2, params.primitives.size)
    assert np.allclose(p.sum(axis=1), 1.0) and np.all(p >= 0)
    top = int(np.argmax(p[0]))
    # established on final: wings about level, descending, at approach speed
    assert abs(params.primitives.bank[top]) <= math.radians(7)
    assert params.primitives.climb_rate[top] < 0
    assert units.mps_to_kt(params.primitives.airspeed[top]) <= 80


def test_short_history_is_extended_back_along_the_velocity():
    s = AircraftState(0.0, 100.0, 0.0, 500.0, math.pi / 2, 50.0)
    track = agent_track(Agent("x", s, "26"), 20)
    assert track.shape == (21, 3)
    assert np.allclose(track[-1], s.position) and track[0, 0] == pytest.approx(100.0 - 20 * 50.0)


def test_weights_for_another_primitive_set_are_refused(airport, params):
    other = PrimitiveSet(params.primitives.airspeed[:126], params.primitives.bank[:126],
                         params.primitives.climb_rate[:126], 20.0, params.primitives.times)
    with pytest.raises(SocialModelError, match="another primitive set .*train-social"):
        load_weights(WEIGHTS, FeatureLayout.for_airport(airport), other, airport)


def test_weights_for_another_feature_layout_are_refused(airport, params):
    layout = replace(FeatureLayout.for_airport(airport), neighbours=6)
    with pytest.raises(SocialModelError, match="another feature layout.*neighbours"):
        load_weights(WEIGHTS, layout, params.primitives, airport)
    with pytest.raises(SocialModelError, match="trained for KBTP"):
        load_weights(WEIGHTS, FeatureLayout.for_airport(airport), params.primitives,
                     replace(airport, icao="KTST"))


def test_missing_or_broken_weights_say_how_to_train(airport, params, tmp_path):
    with pytest.raises(SocialModelError, match="not found; train them with `companion train-social"):
        LearnedSocial(tmp_path / "none.pt", airport, params.primitives)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"definitely not torch")
    with pytest.raises(SocialModelError, match="not a readable social-model weights file"):
        LearnedSocial(junk, airport, params.primitives)


def run(module, *args):
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True,
                          timeout=900)


@pytest.mark.slow
def test_train_and_evaluate_from_generated_data(tmp_path):
    data, weights = tmp_path / "data", tmp_path / "w.pt"
    r = run("sitl.cli", "gen-data", "--hours", "1.5", "--seed", "4", "--out", str(data))
    assert r.returncode == 0, r.stderr
    r = run("companion.cli", "train-social", "--data", str(data), "--out", str(weights), "--epochs", "3")
    assert r.returncode == 0, r.stderr
    assert weights.stat().st_size < 5_000_000
    r = run("companion.cli", "eval-social", "--data", str(data), "--weights", str(weights),
            "--split", "train", "--out", str(tmp_path / "eval.json"))
    assert r.returncode == 0, r.stderr
    report = json.loads((tmp_path / "eval.json").read_text())
    for model in ("learned", "constant_velocity"):
        for k in ("top1", "top5", "ade_20s_km", "fde_20s_km", "ade_60s_km", "fde_60s_km"):
            assert report[model][k] >= 0
    assert report["learned"]["top5"] >= report["learned"]["top1"]


def test_train_social_refuses_one_scene_it_cannot_hold_a_validation_scene_out_of(tmp_path):
    data = tmp_path / "data"
    (data / "train").mkdir(parents=True)        # one aircraft, two minutes of a straight track (TrajAir rows)
    (data / "train" / "scene_00000.txt").write_text("".join(
        f"{t} 1 {-6.0 + 0.045 * t:.4f} 0.3000 1.0000 -4.00 3.00\n" for t in range(1, 121)))
    r = run("companion.cli", "train-social", "--data", str(data), "--out", str(tmp_path / "w.pt"))
    assert r.returncode == 2 and "1 training scene(s) and no val/ folder" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "w.pt").exists()


def test_train_social_refuses_a_folder_without_train(tmp_path):
    r = run("companion.cli", "train-social", "--data", str(tmp_path), "--out", str(tmp_path / "w.pt"))
    assert r.returncode == 2 and "no train/ folder" in r.stderr and "Traceback" not in r.stderr
