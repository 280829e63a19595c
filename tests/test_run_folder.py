"""A stopped self-play run loses nothing, and --resume finishes it with the
episodes a run started afresh would have written."""
import json
import signal
import subprocess
import sys
import time

import pytest

from sitl.experiments.run_folder import EPISODES, MANIFEST, RunFolder, RunFolderError

TIMING = {"wall_s", "decision_ms_p50", "decision_ms_p99"}
RUN = ["selfplay", "--planner", "pattern", "--agents", "2", "--episodes", "30", "--seed", "12",
       "--jobs", "1", "--plots", "0"]


def sitl(*args):
    return subprocess.run([sys.executable, "-m", "sitl.cli", *args], capture_output=True, text=True, timeout=600)


def _lines(path):
    return (path / EPISODES).read_text().splitlines()


def _summary(path):
    return {k: v for k, v in json.loads((path / "summary.json").read_text()).items() if k not in TIMING}


def test_a_killed_run_resumes_to_the_episodes_and_summary_of_an_unbroken_run(tmp_path):
    whole, broken = tmp_path / "whole", tmp_path / "broken"
    assert sitl(*RUN, "--out", str(whole)).returncode == 0
    proc = subprocess.Popen([sys.executable, "-m", "sitl.cli", *RUN, "--out", str(broken)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if (broken / EPISODES).exists() and len(_lines(broken)) >= 5:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    kept = _lines(broken)
    assert 5 <= len(kept) < 30, "the run was stopped part-way, its finished episodes on disk"
    assert not (broken / "summary.json").exists()

    r = sitl(*RUN, "--out", str(broken), "--resume")
    assert r.returncode == 0, r.stderr
    assert f"resuming, {len(kept)} of 30 episodes already flown" in r.stdout
    assert _lines(broken) == _lines(whole)
    assert _summary(broken) == _summary(whole)


def test_resume_refuses_a_folder_of_another_experiment(tmp_path):
    out = tmp_path / "run"
    short = [a if a != "30" else "2" for a in RUN]
    assert sitl(*short, "--out", str(out)).returncode == 0
    r = sitl(*[a if a != "12" else "13" for a in short], "--out", str(out), "--resume")
    assert r.returncode == 2 and "holds another experiment (seed was 12, now 13)" in r.stderr
    assert "Traceback" not in r.stderr
    # another install of the numerical packages may fly the same code differently: not resumed across
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["versions"]["numpy"] and manifest["versions"]["jsbsim"] and manifest["versions"]["python"]
    manifest["versions"]["numpy"] = "0.0.1"
    (out / MANIFEST).write_text(json.dumps(manifest))
    r = sitl(*short, "--out", str(out), "--resume")
    assert r.returncode == 2 and "holds another experiment (versions was" in r.stderr and "0.0.1" in r.stderr
    (out / MANIFEST).unlink()
    r = sitl(*short, "--out", str(out), "--resume")
    assert r.returncode == 2 and "run.json is missing" in r.stderr and "Traceback" not in r.stderr


MANIFEST_OF = {"planner": "pattern", "agents": 2, "seed": 4}


def _episode(e, seed=4):
    return json.dumps({"episode": e, "seed": seed, "agents": []})


def test_a_line_cut_short_at_the_end_is_flown_again_but_one_broken_inside_is_an_error(tmp_path):
    (tmp_path / MANIFEST).write_text(json.dumps({**MANIFEST_OF, "elapsed_s": 12.5}))
    (tmp_path / EPISODES).write_text(_episode(0) + "\n" + _episode(1) + "\n" + _episode(2)[:9])
    folder = RunFolder(tmp_path, MANIFEST_OF)
    assert sorted(folder.start(resume=True, episodes=5)) == [0, 1]
    assert folder.elapsed_before_s == 12.5
    folder.add(json.loads(_episode(2)), elapsed_s=1.0)
    assert [json.loads(x)["episode"] for x in _lines(tmp_path)] == [0, 1, 2]
    assert json.loads((tmp_path / MANIFEST).read_text())["elapsed_s"] == 13.5

    (tmp_path / EPISODES).write_text(_episode(0) + "\n{not json\n" + _episode(2) + "\n")
    with pytest.raises(RunFolderError, match="line 2 is not a JSON episode record"):
        RunFolder(tmp_path, MANIFEST_OF).start(resume=True, episodes=5)
    (tmp_path / EPISODES).write_text(_episode(0, seed=5) + "\n")
    with pytest.raises(RunFolderError, match="line 1 is an episode of seed 5, not 4"):
        RunFolder(tmp_path, MANIFEST_OF).start(resume=True, episodes=5)
    (tmp_path / MANIFEST).write_text("{broken")
    with pytest.raises(RunFolderError, match="run.json is not valid JSON"):
        RunFolder(tmp_path, MANIFEST_OF).start(resume=True, episodes=5)


def test_an_archived_run_is_small_and_tables_and_compares_as_the_run(tmp_path, capsys):
    """`sitl archive` keeps a finished run in a few kB (no tracks, no per-decision
    latencies); `sitl table` and `sitl compare` give the same output from it."""
    import gzip

    from sitl.cli import main

    def run(*args):
        capsys.readouterr()
        code = main(list(map(str, args)))
        out, err = capsys.readouterr()
        return code, out, err
    out, kept = tmp_path / "run", tmp_path / "kept"
    assert run("selfplay", "--planner", "sorts,pattern", "--agents", "2", "--episodes", "3", "--seed", "4",
               "--jobs", "1", "--plots", "0", "--out", out)[0] == 0
    runs = [out / "sorts-learned_2", out / "pattern_2"]
    assert run("archive", *runs, "--into", kept)[0] == 0
    archived = [kept / p.name for p in runs]
    for a, p in zip(archived, runs, strict=True):
        assert sorted(f.name for f in a.iterdir()) == ["episodes.jsonl.gz", "run.json", "summary.json"]
        assert (a / "summary.json").read_text() == (p / "summary.json").read_text()
        whole = [json.loads(x) for x in _lines(p)]
        slim = [json.loads(x) for x in gzip.open(a / "episodes.jsonl.gz", "rt").read().splitlines()]
        assert [e["episode"] for e in slim] == [e["episode"] for e in whole]
        assert all("track" not in ag and "decision_ms" not in ag and "outcome" in ag
                   for e in slim for ag in e["agents"])
        assert (a / "episodes.jsonl.gz").stat().st_size < (p / EPISODES).stat().st_size / 5
    table = run("table", *archived)
    assert table[0] == 0 and "| Human (pattern pilots) |" in table[1]
    assert table[1] == run("table", *runs)[1]
    assert run("compare", *archived)[1] == run("compare", *runs)[1]
    # a stopped run (no summary yet) is not archived; nothing is written for it
    (runs[1] / "summary.json").unlink()
    code, _, err = run("archive", runs[1], "--into", tmp_path / "more")
    assert code == 2 and "no summary.json: not a finished self-play run" in err and not (tmp_path / "more").exists()
    # a broken archive is named
    (archived[0] / "episodes.jsonl.gz").write_bytes(b"not gzip")
    code, _, err = run("compare", *archived)
    assert code == 2 and "episodes.jsonl.gz: not a readable archive" in err
