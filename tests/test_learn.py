"""`companion learn` on a small recorded set: three of the companion's own
flights at KBTP, their ADS-B traffic made into TrajAir data, the model
fine-tuned and judged on the flight held out, the files written only if
it is better there; bad input refused before anything is written."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from companion.airspace.airport import load_airport
from companion.cli import main as companion_main
from companion.config import params_path
from companion.sorts import CostMap, LearnedSocial, load_planner_params
from sitl.scenario import DEFAULT_SCENARIO


HABIT = params_path("examples", "wide-pattern-pilots.toml")


def flights(root: Path, n: int = 3) -> list[Path]:
    """n demo flights at once (each in lockstep), the traffic arriving from other bearings each time,
    its pilots flying the example habit (a wide pattern joined square), their styles drawn anew."""
    procs = []
    for k in range(n):
        scenario = root / f"s{k}.toml"
        text = DEFAULT_SCENARIO.read_text().replace('airport = "airports/kbtp.toml"',
                                                    f'airport = "{params_path("airports", "kbtp.toml")}"')
        text = text.replace('aircraft_params = "aircraft/c172p.toml"',
                            f'aircraft_params = "{params_path("aircraft", "c172p.toml")}"')
        scenario.write_text(text.replace("bearing_deg = 230", f"bearing_deg = {200 + 30 * k}").replace(
            "duration_s = 1800", "duration_s = 900"))
        procs.append(subprocess.Popen([sys.executable, "-m", "companion.cli", "demo", "--scenario", str(scenario),
                                       "--out", str(root / f"f{k}"), "--pilots", str(HABIT), "--seed", str(50 + k)],
                                      stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, text=True))
    out = []
    for k, p in enumerate(procs):
        text, _ = p.communicate(timeout=900)
        assert (root / f"f{k}" / "companion" / "flight.tlog").is_file(), text[-3000:]
        sitl = json.loads((root / f"f{k}" / "sitl" / "summary.json").read_text())
        assert (sitl["seed"], sitl["pilots"]) == (50 + k, str(HABIT))
        out.append(root / f"f{k}" / "companion")
    return out


@pytest.mark.slow
def test_learn_turns_recorded_traffic_into_a_model_judged_on_a_flight_held_out(tmp_path):
    logs = flights(tmp_path)
    out = tmp_path / "learned"
    code = companion_main(["learn", *map(str, logs), "--airport", str(params_path("airports", "kbtp.toml")),
                           "--out", str(out), "--epochs", "2"])
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    manifest = json.loads((out / "data" / "manifest.json").read_text())
    assert [f["split"] for f in manifest["flights"]] == ["train", "train", "test"]
    assert all(f["tracks"] >= 2 for f in manifest["flights"])          # both traffic aircraft, each flight
    assert report["test_samples"] > 100 and report["train_samples"] > 0
    for who in ("learned", "in_use", "constant_velocity"):
        assert report["held_out"][who]["ade_20s_km"] > 0
    better = report["held_out"]["learned"]["ade_20s_km"] < report["held_out"]["in_use"]["ade_20s_km"]
    assert report["better"] == better
    written = {p.name for p in out.iterdir()}
    if better:          # the new files fly: the model at the airport, the map with its recorded tracks
        assert {"social.npz", "social.md", "costmap.npz", "sorts.toml"} <= written
        assert load_planner_params(out / "sorts.toml").social_weights.resolve() == (out / "social.npz").resolve()
        airport = load_airport()
        params = load_planner_params()
        LearnedSocial(out / "social.npz", airport, params.primitives)
        cm = CostMap.load(out / "costmap.npz", airport, params.costmap)
        assert any("TrajAir tracks" in s for s in cm.meta["sources"])
    else:
        assert not written & {"social.npz", "costmap.npz", "sorts.toml"}


def test_demo_refuses_a_pilots_file_that_is_not_there(tmp_path, capsys):
    assert companion_main(["demo", "--pilots", str(tmp_path / "none.toml"), "--out", str(tmp_path / "d")]) == 2
    assert "--pilots" in capsys.readouterr().err and not (tmp_path / "d").exists()


def test_learn_refuses_too_few_flights_and_a_folder_in_use(tmp_path, capsys):
    kbtp = str(params_path("airports", "kbtp.toml"))
    assert companion_main(["learn", str(tmp_path), "--airport", kbtp, "--out", str(tmp_path / "o")]) == 2
    assert "it needs at least 3" in capsys.readouterr().err
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "keep.txt").write_text("mine")
    args = ["learn", str(tmp_path), str(tmp_path), str(tmp_path), "--airport", kbtp, "--out", str(tmp_path / "o")]
    assert companion_main(args) == 2
    assert "not empty" in capsys.readouterr().err and (tmp_path / "o" / "keep.txt").read_text() == "mine"


def test_the_planner_file_learn_writes_names_the_new_model_beside_it_wherever_the_folder_goes(tmp_path):
    from companion.app.learn import _planner_file
    out = tmp_path / "learned"
    out.mkdir()
    shutil.copy(params_path("social", "runway-v2.npz"), out / "social.npz")
    _planner_file(params_path("sorts.toml"), out / "social.npz", out / "sorts.toml")
    moved = shutil.move(out, tmp_path / "elsewhere")
    params = load_planner_params(Path(moved) / "sorts.toml")
    assert params.social_weights.resolve() == (Path(moved) / "social.npz").resolve()
    shipped = load_planner_params()
    assert (params.mcts, params.primitives.airspeed.tolist(), params.separation) == (
        shipped.mcts, shipped.primitives.airspeed.tolist(), shipped.separation)
    # a planner file that leaves weights to its default gets the line too
    bare = tmp_path / "bare.toml"
    bare.write_text("\n".join(ln for ln in params_path("sorts.toml").read_text().splitlines()
                              if not ln.startswith("weights")) + "\n")
    assert load_planner_params(bare).social_weights == shipped.social_weights
    _planner_file(bare, Path(moved) / "social.npz", Path(moved) / "bare.toml")
    assert load_planner_params(Path(moved) / "bare.toml").social_weights.resolve() == (
        Path(moved) / "social.npz").resolve()
