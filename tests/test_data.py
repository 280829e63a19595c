"""Synthetic TrajAir data and the TrajAir scene loader."""
import json
import math

import numpy as np
import pytest

from companion.trajair import (TrajAirError, load_scenes, read_trajair_file, split_scenes,
                               to_local_track, wind_components, write_trajair_file)
from sitl.experiments.gendata import GenSetup, generate, plan_scenes
from sitl.traffic.pilots import PilotConfig


def test_scenes_split_at_frame_gaps(tmp_path):
    rows = [(f, 1, 0.01 * f, 0.0, 0.7, 1.0, 0.0) for f in range(1, 31)]
    rows += [(f, 2, 0.0, 0.01 * f, 0.7, 1.0, 0.0) for f in range(10, 31)]
    rows += [(f, 3, 0.5, 0.5, 0.7, 1.0, 0.0) for f in range(100, 141)]      # after a 69-s gap
    f = tmp_path / "two_scenes.txt"
    write_trajair_file(f, rows)
    scenes = split_scenes(read_trajair_file(f))
    assert [(s.first_frame, s.last_frame) for s in scenes] == [(1, 30), (100, 140)]
    assert sorted(scenes[0].tracks) == [1, 2] and sorted(scenes[1].tracks) == [3]
    frames, xyz, wind = scenes[0].tracks[1]
    assert np.array_equal(frames, np.arange(1, 31)) and xyz[4, 0] == pytest.approx(0.05)
    assert load_scenes(tmp_path)[1].tracks[3][0][0] == 100


def test_wind_components_follow_the_frame(airport):
    frame = airport.trajair_frame                      # +x along runway 08 (072 deg)
    from companion.geo import wind_vector
    b = frame.x_bearing_rad
    hw, cw = wind_components(frame, wind_vector(b, 10.0))                   # wind straight down 08
    assert hw == pytest.approx(10.0) and cw == pytest.approx(0.0, abs=1e-9)
    hw, cw = wind_components(frame, wind_vector(b + math.pi / 2, 10.0))     # from the right of 08
    assert hw == pytest.approx(0.0, abs=1e-9) and cw == pytest.approx(10.0)


def test_gen_data_writes_trajair_splits_and_a_manifest(airport, rules, tmp_path):
    setup = GenSetup(airport=airport, rules=rules, pilots=PilotConfig.load(), out=tmp_path)
    m = generate(setup, 0.75, seed=3, jobs=1)
    assert m["hours"] >= 0.75 and sum(m["splits"].values()) == len(m["scenes"])
    again = plan_scenes(0.75, 3, airport)
    assert [(s["index"], s["split"]) for s in m["scenes"]] == again          # seeded, order-free
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["scenes"][0]["file"].endswith(".txt")
    for s in m["scenes"]:
        table = read_trajair_file(tmp_path / s["file"])
        assert len(table.frame) == s["rows"]
        # a quiet spell with nobody airborne splits a file into scenes, as in TrajAir
        for scene in split_scenes(table):
            for frames, xyz, _ in scene.tracks.values():
                assert np.all(np.diff(frames) == 1)
                pts = to_local_track(airport.trajair_frame, xyz)
                assert np.all(np.hypot(pts[:, 0], pts[:, 1]) < 16000)
                assert np.all(pts[:, 2] > airport.field_elevation - 5)
    # TrajAir km: altitudes are MSL, so every z is above field elevation (0.38 km)
    assert all(read_trajair_file(tmp_path / s["file"]).xyz_km[:, 2].min() > 0.37 for s in m["scenes"])


def test_loading_a_folder_without_data_is_refused(tmp_path):
    with pytest.raises(TrajAirError, match="holds no .txt files"):
        load_scenes(tmp_path)
