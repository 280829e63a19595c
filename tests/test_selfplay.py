"""The self-play experiment: protocol, determinism, outputs and the command line."""
import json
import subprocess
import sys

import numpy as np
import pytest

from sitl.experiments.config import SelfPlayConfig
from sitl.experiments.selfplay import OUTCOMES, Setup, run_episode, run_episodes, summarise


@pytest.fixture(scope="module")
def setup_for(airport, rules, params, costmap):
    cfg = SelfPlayConfig.load()
    return lambda planner: Setup(airport, rules, params, cfg, costmap, planner)


def test_same_seed_same_episode_other_seed_other_episode(setup_for):
    s = setup_for("sorts")
    a = run_episode(s, 2, 11, 0)
    b = run_episode(s, 2, 11, 0)
    c = run_episode(s, 2, 12, 0)

    def strip(ep):
        return [{k: v for k, v in ag.items() if k != "decision_ms"} for ag in ep["agents"]]
    assert strip(a) == strip(b)
    assert [x["spawn_bearing_deg"] for x in a["agents"]] != [x["spawn_bearing_deg"] for x in c["agents"]]


def test_parallel_runs_give_the_same_results(setup_for):
    s = setup_for("ablation")
    serial = run_episodes(s, 3, 3, 5, jobs=1)
    parallel = run_episodes(s, 3, 3, 5, jobs=2)

    def key(eps):
        return [[(a["outcome"], a["track"][-1]) for a in e["agents"]] for e in eps]
    assert key(serial) == key(parallel)


def test_spawn_protocol(setup_for, airport):
    ep = run_episode(setup_for("ablation"), 4, 3, 1)
    bearings = sorted(a["spawn_bearing_deg"] for a in ep["agents"])
    gaps = np.diff(bearings + [bearings[0] + 360])
    assert gaps.min() >= 30 - 1e-6
    for a in ep["agents"]:
        e, n, z = a["track"][0]
        assert np.hypot(e, n) == pytest.approx(10000, abs=1)
        assert 1300 <= a["spawn_height_ft_agl"] <= 1700
        assert a["outcome"] in OUTCOMES


def test_summary_fractions(setup_for):
    res = run_episodes(setup_for("sorts"), 2, 2, 21)
    s = summarise(res, "sorts", 2, 21, 1.0)
    for k in ("planner", "world", "agents", "episodes", "seed", "success", "los", "nmac", "timeout",
              "offtrack", "reference_error_km", "decision_ms_p50", "decision_ms_p99", "wall_s"):
        assert k in s
    assert sum(s[o] for o in OUTCOMES) == pytest.approx(1.0)
    assert all(0.0 <= s[k] <= 1.0 for k in OUTCOMES + ("nmac", "los_300m"))
    assert s["success"] > 0, "two SoRTS arrivals in calm-to-light wind should mostly land"


def sitl(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "sitl.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=900)


@pytest.mark.slow
def test_selfplay_command_writes_its_outputs(tmp_path):
    out = tmp_path / "run"
    r = sitl("selfplay", "--planner", "sorts", "--agents", "2", "--episodes", "2", "--seed", "3",
             "--out", str(out), "--plots", "1")
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["planner"] == "sorts" and summary["agents"] == 2 and summary["episodes"] == 2
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 2 and len(json.loads(lines[0])["agents"]) == 2
    table = (out / "table.md").read_text()
    assert "| 2 | SoRTS (learned) |" in table and "Success" in table
    pngs = list(out.glob("episode_*.png"))
    assert pngs and pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    merged = sitl("table", str(out))
    assert merged.returncode == 0 and "| 2 | SoRTS (learned) |" in merged.stdout


@pytest.mark.parametrize("args, message", [
    (["selfplay", "--planner", "greedy"], "planner must be one of"),
    (["selfplay", "--agents", "two"], "expected agent counts"),
    (["selfplay", "--episodes", "0"], "--episodes must be >= 1"),
    (["selfplay", "--agents", "13"], "at most 12 agents fit on the spawn ring"),
    (["selfplay", "--config", "/nonexistent/selfplay.toml"], "selfplay.toml: file not found"),
    (["table", "/nonexistent/summary.json"], "no such summary file"),
])
def test_bad_command_lines_get_a_clear_error_not_a_traceback(tmp_path, args, message):
    r = sitl(*args, "--out", str(tmp_path)) if args[0] == "selfplay" else sitl(*args)
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr


def test_a_broken_config_file_is_named(tmp_path):
    from companion.config import params_path
    bad = tmp_path / "selfplay.toml"
    bad.write_text(params_path("selfplay.toml").read_text().replace("radius_m = 10000", "radius_m = 'far'"))
    r = sitl("selfplay", "--config", str(bad), "--out", str(tmp_path / "o"), "--episodes", "1")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "selfplay.toml: key 'spawn.radius_m': expected a number" in r.stderr
