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
from companion.sorts import PrimitiveSet
from companion.sorts import LearnedSocial, SocialModelError, agent_track, load_weights
from companion.types import Agent, AircraftState, Scene

WEIGHTS = params_path("social", "pattern-v1.npz")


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
        load_weights(WEIGHTS, other, airport)


def test_weights_for_another_feature_layout_are_refused(airport, params, tmp_path):
    from companion.sorts import read_weights, write_weights
    arrays, width, meta, layout = read_weights(WEIGHTS, params.primitives, airport)
    write_weights(tmp_path / "six.npz", arrays, width, replace(layout, neighbours=6), params.primitives,
                  [airport.icao], meta)
    with pytest.raises(SocialModelError, match="another feature layout.*neighbours"):
        load_weights(tmp_path / "six.npz", params.primitives, airport)


def test_missing_or_broken_weights_say_how_to_train(airport, params, tmp_path):
    with pytest.raises(SocialModelError, match="not found; train them with `companion train-social"):
        LearnedSocial(tmp_path / "none.pt", airport, params.primitives)
    for name in ("junk.pt", "junk.npz"):
        junk = tmp_path / name
        junk.write_bytes(b"definitely not weights")
        with pytest.raises(SocialModelError, match="not a readable social-model weights file"):
            LearnedSocial(junk, airport, params.primitives)


def test_the_numpy_forward_pass_gives_the_torch_network_s_distribution(airport, params):
    """Flying runs the network in numpy (no torch), training in torch: over
    encoded scenes of every kind (alone, with neighbours, none around) the two
    give the same distribution over the primitives."""
    import numpy as np
    import torch

    from companion.sorts import encode_features
    net, _, layout = load_weights(WEIGHTS, params.primitives, airport)
    flown = LearnedSocial(WEIGHTS, airport, params.primitives).net
    rng = np.random.default_rng(3)
    runway = airport.runways[0]
    for n in (1, 2, 5):
        for _ in range(20):
            start = runway.threshold + rng.uniform(-6000, 6000, 2)
            heading = rng.uniform(0, 2 * np.pi, n)
            t = np.arange(layout.history_s + 1)[:, None]
            tracks = np.stack([np.column_stack([start[0] + 30 * np.sin(h) * t[:, 0] + rng.uniform(-2000, 2000),
                                                start[1] + 30 * np.cos(h) * t[:, 0] + rng.uniform(-2000, 2000),
                                                np.full(len(t), airport.field_elevation + rng.uniform(100, 600))])
                               for h in heading])
            goals = rng.integers(0, len(airport.runways), n)
            ego, nbr, mask = encode_features(layout, airport, tracks, goals, (3.0, -2.0), list(range(n)))
            with torch.inference_mode():
                want = torch.softmax(net(torch.from_numpy(ego), torch.from_numpy(nbr), torch.from_numpy(mask)),
                                     -1).numpy()
            got = flown.probabilities(ego, nbr, mask)
            np.testing.assert_allclose(got, want, rtol=2e-4, atol=1e-7)
            assert np.array_equal(got.argmax(-1), want.argmax(-1))


def test_flying_the_learned_social_module_loads_no_torch():
    code = ("import sys\nfrom companion.airspace.airport import load_airport, PatternRules\n"
            "from companion.sorts import load_planner_params, make_social\n"
            "s = make_social(load_planner_params(), load_airport())\n"
            "print(type(s).__name__, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["LearnedSocial", "False"], out.stdout + out.stderr


def test_weights_of_an_earlier_version_in_torch_s_format_are_still_read(airport, params, tmp_path):
    import json

    import numpy as np
    import torch

    from companion.sorts import read_weights
    arrays, width, meta, _ = read_weights(WEIGHTS, params.primitives, airport)
    with np.load(WEIGHTS) as z:
        head = json.loads(str(z["__head__"]))
    old = tmp_path / "old.pt"
    torch.save({"format": 1, "layout": json.dumps(head["layout"]), "primitives": json.dumps(head["primitives"]),
                "airport": airport.icao, "width": width, "meta": json.dumps(meta),
                "state_dict": {k: torch.from_numpy(v) for k, v in arrays.items()}}, old)
    back, w2, m2, _ = read_weights(old, params.primitives, airport)
    assert w2 == width and m2 == meta and all(np.array_equal(back[k], arrays[k]) for k in arrays)


def run(module, *args):
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True,
                          timeout=900)


@pytest.mark.slow
def test_train_and_evaluate_from_generated_data(tmp_path):
    data, weights = tmp_path / "data", tmp_path / "w.npz"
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
    r = run("companion.cli", "train-social", "--data", str(data), "--out", str(tmp_path / "w.npz"))
    assert r.returncode == 2 and "1 training scene(s) and no val/ folder" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "w.npz").exists()


def test_train_social_refuses_a_folder_without_train(tmp_path):
    r = run("companion.cli", "train-social", "--data", str(tmp_path), "--out", str(tmp_path / "w.npz"))
    assert r.returncode == 2 and "no train/ folder" in r.stderr and "Traceback" not in r.stderr


def test_weights_whose_arrays_do_not_fit_the_network_are_refused(airport, params, tmp_path):
    """A file that names the right layout and primitives but whose arrays are
    cut or missing is refused when loaded, not at the first decision."""
    from companion.sorts import read_weights, write_weights
    arrays, width, meta, layout = read_weights(WEIGHTS, params.primitives, airport)
    cut = dict(arrays, **{"head.2.weight": arrays["head.2.weight"][:10]})
    write_weights(tmp_path / "cut.npz", cut, width, layout, params.primitives, [airport.icao], meta)
    with pytest.raises(SocialModelError, match="do not fit the network"):
        LearnedSocial(tmp_path / "cut.npz", airport, params.primitives)
    missing = {k: v for k, v in arrays.items() if k != "query.bias"}
    write_weights(tmp_path / "missing.npz", missing, width, layout, params.primitives, [airport.icao], meta)
    with pytest.raises(SocialModelError, match=r"\(no query.bias\)"):
        LearnedSocial(tmp_path / "missing.npz", airport, params.primitives)
