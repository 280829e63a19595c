"""Bad input on the command line: a clear error naming what was wrong, exit 2,
no traceback, and nothing the user had is overwritten or lost."""
from __future__ import annotations

import hashlib
import json

import pytest

from companion.cli import main as companion_main
from sitl.cli import main as sitl_main

from cli_harness import run


def digest(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.mark.parametrize("args, says", [
    (["selfplay", "--agents", "1"], "agent counts of 2 or more"),
    (["selfplay", "--agents", "2-3000000000"], "agent counts of 2 or more"),     # refused before it is built
    (["selfplay", "--plots", "-1"], "whole number >= 0"),
    (["traffic", "--hours", "nan"], "finite number > 0"),
    (["traffic", "--hours", "inf"], "finite number > 0"),
    (["traffic", "--wind-kt", "-20"], "finite number >= 0"),
    (["traffic", "--departures", "1.5"], "number from 0 to 1"),
    (["gen-data", "--hours", "nan", "--out", "x"], "finite number > 0"),
    (["bench", "--sim-seconds", "0"], "finite number > 0"),
    (["traffic", "--wind-from", "nan"], "degrees from 0 to 360"),
    (["relay", "--listen", "70000", "--forward", "1"], "port number 1..65535"),
    (["relay", "--loss", "2", "--listen", "1", "--forward", "2"], "number from 0 to 1"),
    (["relay", "--delay", "-1", "--listen", "1", "--forward", "2"], "seconds from 0 to 60"),
])
def test_numbers_out_of_range_are_refused_by_the_option(capsys, args, says):
    code, err = run(sitl_main, capsys, *args)
    assert code == 2 and says in err and f"argument {args[1]}" in err


def test_an_output_folder_that_is_a_file_is_named(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    code, err = run(sitl_main, capsys, "selfplay", "--planner", "pattern", "--episodes", "1", "--out", afile)
    assert code == 2 and f"{afile}: is a file, expected a folder" in err
    code, err = run(sitl_main, capsys, "selfplay", "--planner", "pattern", "--episodes", "1",
                    "--out", afile / "below")
    assert code == 2 and "part of this path is a file, expected a folder" in err
    assert afile.read_text() == "mine"


def test_a_finished_run_is_not_flown_over_without_resume(tmp_path, capsys):
    out = tmp_path / "run"
    assert run(sitl_main, capsys, "selfplay", "--planner", "pattern", "--episodes", "2", "--seed", "3",
               "--jobs", "1", "--plots", "0", "--out", out)[0] == 0
    before = digest(out)
    code, err = run(sitl_main, capsys, "selfplay", "--planner", "pattern", "--episodes", "2", "--seed", "4",
                    "--jobs", "1", "--plots", "0", "--out", out)
    assert code == 2 and "already holds a run (2 episodes in episodes.jsonl)" in err and "--resume" in err
    assert digest(out) == before


def test_the_sitl_does_not_write_over_another_runs_outputs(tmp_path, capsys):
    out = tmp_path / "sitl"
    out.mkdir()
    (out / "summary.json").write_text('{"mine": true}')
    code, err = run(sitl_main, capsys, "run", "--fast", "--duration", "2", "--out", out)
    assert code == 2 and "holds the outputs of another SITL run" in err
    assert json.loads((out / "summary.json").read_text()) == {"mine": True}


def test_a_dataset_is_generated_only_into_a_new_or_empty_folder(tmp_path, capsys):
    data = tmp_path / "data"
    (data / "val").mkdir(parents=True)
    (data / "val" / "scene_00007.txt").write_text("an older dataset's scene")
    code, err = run(sitl_main, capsys, "gen-data", "--hours", "0.02", "--seed", "5", "--out", data)
    assert code == 2 and "not an empty folder" in err
    assert sorted(p.name for p in data.rglob("*")) == ["scene_00007.txt", "val"]


def test_trained_weights_are_not_overwritten_nor_written_into_a_folder(tmp_path, capsys):
    weights = tmp_path / "w.npz"
    weights.write_bytes(b"weights trained for hours")
    code, err = run(companion_main, capsys, "train-social", "--data", tmp_path, "--out", weights)
    assert code == 2 and "exists; not overwritten" in err
    assert weights.read_bytes() == b"weights trained for hours"
    code, err = run(companion_main, capsys, "train-social", "--data", tmp_path, "--out", tmp_path)
    assert code == 2 and "is a folder, expected a weights file" in err
    code, err = run(companion_main, capsys, "train-social", "--data", tmp_path, "--out", tmp_path / "w.pt")
    assert code == 2 and "written as .npz" in err and not (tmp_path / "w.pt").exists()


@pytest.mark.parametrize("flag, value, says", [
    ("--name", "../../evil", "a unit name is letters"),
    ("--name", "a b", "a unit name is letters"),
    ("--user", "root\nExecStartPre=/bin/evil", "not a user name"),
    ("--user", "no-such-user-here", "no such user on this machine"),
    ("--connect", "/dev/ttyS0,57600\nExecStartPre=/bin/evil", "control character"),
])
def test_the_service_unit_takes_no_names_or_lines_it_should_not(tmp_path, capsys, flag, value, says):
    units = tmp_path / "units"
    units.mkdir()
    args = {"--connect": "/dev/ttyAMA0,921600", "--name": "sorts-test"}
    args[flag] = value
    extra = [x for k, v in args.items() for x in (k, v)]
    if flag == "--user":
        extra += ["--user", value]
    code, err = run(companion_main, capsys, "install-service", "--unit-dir", units, *extra)
    assert code == 2 and says in err
    assert not list(units.iterdir()) and not list(tmp_path.parent.glob("evil.service"))


def test_broken_summaries_and_flight_headers_are_named(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "summary.json").write_text("[1, 2]")
    code, err = run(sitl_main, capsys, "table", run_dir)
    assert code == 2 and "not a self-play run summary" in err
    (run_dir / "summary.json").write_bytes(b"\xe2\x28\xa1 not text")
    code, err = run(sitl_main, capsys, "table", run_dir)
    assert code == 2 and "summary.json: not a text file" in err
    log = tmp_path / "log"
    log.mkdir()
    (log / "decisions.jsonl").write_text(json.dumps({"type": "header", "airport": 5}) + "\n")
    for command in ("plot", "replay"):
        code, err = run(companion_main, capsys, command, log)
        assert code == 2 and "the header's 'airport' must name a file, got 5" in err, command
    toml = tmp_path / "companion.toml"
    toml.write_bytes(b"\x00\xff\xfe binary")
    code, err = run(companion_main, capsys, "check", "--connect", "udpin:127.0.0.1:0", "--config", toml)
    assert code == 2 and f"{toml}: not a text file (TOML expected)" in err


def test_damaged_weights_are_named_without_torchs_pickle_advice(tmp_path, capsys):
    bad = tmp_path / "w.pt"
    bad.write_bytes(b"garbage")
    code, err = run(companion_main, capsys, "eval-social", "--weights", bad, "--data", tmp_path)
    assert code == 2 and f"{bad}: not a readable social-model weights file (damaged" in err
    assert "weights_only" not in err


def test_a_relay_to_itself_and_a_demo_without_an_end_are_refused(tmp_path, capsys):
    code, err = run(sitl_main, capsys, "relay", "--listen", "15002", "--forward", "15002")
    assert code == 2 and "both port 15002" in err
    code, err = run(companion_main, capsys, "demo", "--timeout", "nan", "--out", tmp_path / "demo")
    assert code == 2 and "argument --timeout" in err and not (tmp_path / "demo").exists()
