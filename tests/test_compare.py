"""`sitl compare`: two self-play runs paired episode by episode."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sitl.experiments.compare import CompareError, compare, sign_test, table


def run(folder, outcomes, seed=71, planner="sorts", nmac=()):
    """A run folder whose episode k has agents with outcomes[k] (s = success, t = timeout, l = los)."""
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"planner": planner, "world": "kinematic", "seed": seed}))
    lines = []
    for k, row in enumerate(outcomes):
        agents = [{"id": f"A{i + 1}", "outcome": {"s": "success", "t": "timeout", "l": "los"}[c], "los": c == "l",
                   "nmac": (k, i) in nmac} for i, c in enumerate(row)]
        lines.append(json.dumps({"episode": k, "seed": seed, "agents": agents}))
    (folder / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    return folder


def test_the_sign_test_is_exact():
    assert sign_test(0, 0) == 1.0
    assert sign_test(5, 5) == 1.0
    assert sign_test(10, 0) == pytest.approx(2 / 1024)
    assert sign_test(0, 6) == pytest.approx(2 / 64)
    assert sign_test(7, 3) == pytest.approx(2 * (1 + 10 + 45 + 120) / 1024)


def test_the_same_run_twice_is_no_difference(tmp_path):
    a = run(tmp_path / "a", ["ss", "st", "ls"] * 5)
    r = compare(a, a)
    s = r["rates"]["success"]
    assert s["difference"] == 0 and s["ci95"] == [0, 0] and s["p_value"] == 1.0 and not s["significant"]
    assert r["episodes"] == 15 and r["agent_flights"] == 30


def test_a_planner_that_loses_an_agent_in_ten_of_twenty_episodes_is_significantly_worse(tmp_path):
    a = run(tmp_path / "a", ["ss"] * 20)
    b = run(tmp_path / "b", ["st"] * 10 + ["ss"] * 10, planner="ablation", nmac={(0, 1), (3, 1)})
    r = compare(a, b, seed=3)
    s = r["rates"]["success"]
    assert s["a"] == 1.0 and s["b"] == 0.75 and s["difference"] == -0.25
    assert s["ci95"][0] < -0.25 < s["ci95"][1] < 0, "the interval excludes no difference"
    assert s["episodes_a_higher"] == 10 and s["episodes_b_higher"] == 0
    assert s["p_value"] == pytest.approx(2 / 1024, abs=1e-4) and s["significant"]
    n = r["rates"]["nmac"]
    assert n["b"] == 0.05 and n["p_value"] == 0.5 and not n["significant"], "two episodes prove little"
    text = table(r)
    assert "| success | 100.0 % | 75.0 % | -25.0 [" in text and "significant at 0.05" in text
    assert "20 paired episodes" in text


def test_only_the_episodes_both_flew_are_paired_and_a_cut_last_line_is_skipped(tmp_path):
    a = run(tmp_path / "a", ["ss"] * 10)
    b = run(tmp_path / "b", ["ss"] * 6)
    with (b / "episodes.jsonl").open("a") as fh:
        fh.write('{"episode": 6, "seed": 71, "age')
    assert compare(a, b)["episodes"] == 6


def test_some_aircraft_of_each_episode_are_paired_alone(tmp_path):
    """The pilots A2-A3 of a mixed run (A1 another planner) against the same
    pilots of an all-pilot run: A1 does not count on either side."""
    pilots = run(tmp_path / "pilots", ["tls"] * 20, planner="pattern")
    mixed = run(tmp_path / "mixed", ["lss"] * 20, planner="mix")
    whole = compare(pilots, mixed)["rates"]["success"]
    assert whole["difference"] == pytest.approx(1 / 3, abs=1e-4)
    r = compare(pilots, mixed, agents=("A2", "A3"))
    s = r["rates"]["success"]
    assert s["a"] == 0.5 and s["b"] == 1.0 and s["episodes_b_higher"] == 20 and s["significant"]
    assert r["agent_flights"] == 40 and "A2,A3" in r["a"]
    assert "| 20 / 0 | < 0.0001 |" in table(r)          # 2 / 2^20, not printed as 0
    with pytest.raises(CompareError, match="no agent A4"):
        compare(pilots, mixed, agents=("A2", "A4"))


def test_runs_that_cannot_be_paired_are_refused(tmp_path):
    a = run(tmp_path / "a", ["ss"] * 4)
    with pytest.raises(CompareError, match="different seeds"):
        compare(a, run(tmp_path / "b", ["ss"] * 4, seed=72))
    with pytest.raises(CompareError, match="2 agents in one run, 3 in the other"):
        compare(a, run(tmp_path / "c", ["sss"] * 4))
    with pytest.raises(CompareError, match="not a self-play run"):
        compare(a, tmp_path / "nowhere")
    bad = run(tmp_path / "d", ["ss"] * 4)
    (bad / "episodes.jsonl").write_text("not json\n{}\n")
    with pytest.raises(CompareError, match="line 1 is not JSON"):
        compare(a, bad)


def test_the_command_prints_the_table_and_refuses_bad_input_in_one_line(tmp_path):
    a = run(tmp_path / "a", ["ss"] * 4)
    b = run(tmp_path / "b", ["st"] * 4)
    r = subprocess.run([sys.executable, "-m", "sitl.cli", "compare", str(a), str(b), "--out", str(tmp_path / "c.md")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "| success | 100.0 % | 50.0 % |" in r.stdout and (tmp_path / "c.md").exists()
    assert json.loads((tmp_path / "c.json").read_text())["rates"]["success"]["episodes_a_higher"] == 4
    r = subprocess.run([sys.executable, "-m", "sitl.cli", "compare", str(a), str(tmp_path / "x")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "not a self-play run" in r.stderr and "Traceback" not in r.stderr


def test_the_table_notes_each_planners_difference_from_sorts_and_its_significance(tmp_path):
    from sitl.experiments.compare import attach_versus_sorts, load_run
    from sitl.experiments.report import table_markdown
    base = {"world": "kinematic", "agents": 2, "episodes": 20, "agent_flights": 40, "timeout": 0.0, "offtrack": 0.0,
            "ground": 0.0, "reference_error_km": 0.1, "los_300m": 0.0, "decision_ms_p50": 1.0,
            "decision_ms_p99": 2.0, "los": 0.0, "nmac": 0.0}
    runs = []
    for name, rows, success in (("sorts", ["ss"] * 20, 1.0), ("ablation", ["st"] * 10 + ["ss"] * 10, 0.75),
                                ("pattern", ["ss"] * 19 + ["st"], 0.975)):
        folder = run(tmp_path / name, rows, planner=name)
        summary = {**base, "planner": name, "seed": 71, "success": success,
                   "social": "learned" if name != "pattern" else None}
        runs.append((summary, load_run(folder)[1]))
    attach_versus_sorts(runs)
    assert "versus_sorts" not in runs[0][0]
    ab, pa = runs[1][0]["versus_sorts"]["success"], runs[2][0]["versus_sorts"]["success"]
    assert ab["difference"] == -0.25 and ab["significant"]
    assert pa["difference"] == -0.025 and not pa["significant"], "one episode in twenty is noise"
    text = table_markdown([s for s, _ in runs])
    assert "| **-25.0 [" in text and "-2.5 [" in text and "**-2.5" not in text


def test_the_rates_plot_draws_each_planner_against_the_agents(tmp_path):
    from sitl.experiments.report import plot_rates
    rows = [{"planner": p, "agents": n, "episodes": 10, "seed": 81, "world": "kinematic", "success": s,
             "nmac": 0.0, "ci95": {"success": [s - 0.1, min(s + 0.05, 1.0)], "nmac": [0.0, 0.1]}}
            for p, base in (("sorts", 1.0), ("pattern", 0.8)) for n, s in ((2, base), (3, base - 0.1))]
    out = tmp_path / "rates.png"
    plot_rates(rows, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10000


def test_a_picture_asked_for_as_a_folder_or_without_a_format_goes_where_it_is_said(tmp_path):
    from companion.app.plotting import picture_path
    assert picture_path(tmp_path, "rates.png") == tmp_path / "rates.png"
    assert picture_path(tmp_path / "big", "rates.png") == tmp_path / "big.png"
    assert picture_path(tmp_path / "big.svg", "rates.png") == tmp_path / "big.svg"
