"""The self-play experiment: protocol, determinism, outputs and the command line."""
import json
import subprocess
import sys

from dataclasses import replace

import numpy as np
import pytest

from companion import units

from sitl.experiments.config import SelfPlayConfig
from sitl.cli import main as sitl_main
from sitl.traffic.pilots import PilotConfig
from sitl.experiments.selfplay import OUTCOMES, Setup, run_episode, run_episodes, summarise

from cli_harness import run as run_in_process


@pytest.fixture(scope="module")
def setup_for(airport, rules, params, costmap):
    cfg = SelfPlayConfig.load()
    return lambda planner: Setup(airport=airport, rules=rules, params=params, config=cfg, costmap=costmap,
                                 planner=planner)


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


@pytest.mark.slow
def test_a_table_of_runs_shares_the_workers_and_each_run_is_as_flown_alone(tmp_path, setup_for):
    """Four runs on two workers, the longest first: each run's episodes are
    those it gives flown by itself, in episode order, and the table keeps
    the order asked for."""
    out = tmp_path / "table"
    r = sitl("selfplay", "--planner", "ablation,pattern", "--agents", "2,3", "--episodes", "2", "--seed", "4",
             "--jobs", "2", "--plots", "0", "--out", str(out))
    assert r.returncode == 0, r.stderr

    def flown(ep):
        return [(a["outcome"], a["track"]) for a in ep["agents"]]
    for planner, agents in (("ablation", 3), ("pattern", 2)):
        folder = out / (f"{planner}-learned_{agents}" if planner == "ablation" else f"{planner}_{agents}")
        eps = [json.loads(line) for line in (folder / "episodes.jsonl").read_text().splitlines()]
        assert [e["episode"] for e in eps] == [0, 1]
        alone = run_episodes(replace(setup_for(planner), pilots=PilotConfig.load()), agents, 2, 4)
        assert [flown(e) for e in eps] == [flown(e) for e in alone]
    first = (out / "table.md").read_text().split("\n\n")[0].splitlines()[2:]
    assert [row.split("|")[1].strip() for row in first] == ["2", "2", "3", "3"]


@pytest.mark.parametrize("args, message", [
    (["selfplay", "--planner", "greedy"], "planner must be one of"),
    (["selfplay", "--agents", "two"], "expected agent counts"),
    (["selfplay", "--episodes", "0"], "--episodes must be >= 1"),
    (["selfplay", "--agents", "13"], "--agents 13: 13 agents; at most 12 fit on the spawn ring"),
    (["selfplay", "--mix", "sorts:1,pattern:12"], "--mix sorts:1,pattern:12: 13 agents; at most 12 fit"),
    (["selfplay", "--mix", "sorts:1,pattern:3", "--agents", "4"], "without --planner and --agents"),
    (["selfplay", "--mix", "sorts:1"], "a mix needs at least 2 agents"),
    (["selfplay", "--mix", "sorts:one"], "expected a mix like sorts:1,pattern:3"),
    (["selfplay", "--turbulence", "light"], "--turbulence needs flight dynamics"),
    (["selfplay", "--world", "mavlink", "--planner", "pattern-avoid"], "flies a planner (sorts, ablation or daa)"),
    (["selfplay", "--planner", "daa,pattern-avoid", "--address", "10.0.0.5:6379"], "--address is for --backend ray"),
    (["selfplay", "--config", "/nonexistent/selfplay.toml"], "selfplay.toml: file not found"),
    (["selfplay", "--autopilot", "arduplane"], "--autopilot flies the companions' aircraft: add --world mavlink"),
    (["selfplay", "--world", "mavlink", "--autopilot", "px4"], "--autopilot: expected one of sitl, arduplane"),
    (["selfplay", "--world", "mavlink", "--autopilot", "arduplane:/nonexistent/arduplane"],
     "/nonexistent/arduplane"),
    (["table", "/nonexistent/summary.json"], "no such summary file"),
    (["link-sweep", "--cases", "clean,static"], "--cases: unknown ['static']"),
    (["link-sweep", "--flights", "0"], "--flights must be within 1..1000"),
    (["link-sweep", "--scenario", "/nonexistent/s.toml"], "s.toml"),
    (["run", "--crowd", "-1"], "--crowd must be within 0..500"),
    (["run", "--seed", "-3"], "--seed must be >= 0"),
])
def test_bad_command_lines_get_a_clear_error_not_a_traceback(tmp_path, capsys, args, message):
    out = ("--out", tmp_path) if args[0] in ("selfplay", "link-sweep", "run") else ()
    code, err = run_in_process(sitl_main, capsys, *args, *out)
    assert code == 2
    assert message in err


def test_a_broken_config_file_is_named(tmp_path):
    from companion.config import params_path
    bad = tmp_path / "selfplay.toml"
    bad.write_text(params_path("selfplay.toml").read_text().replace("radius_m = 10000", "radius_m = 'far'"))
    r = sitl("selfplay", "--config", str(bad), "--out", str(tmp_path / "o"), "--episodes", "1")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "selfplay.toml: key 'spawn.radius_m': expected a number" in r.stderr


# -- mixed traffic, pairs, intervals, turbulence --------------------------------------------
def _mixed(airport, rules, params, costmap, roles, world="kinematic", **kw):
    from sitl.traffic.pilots import PilotConfig
    return Setup(airport=airport, rules=rules, params=params, config=SelfPlayConfig.load(), costmap=costmap,
                 planner="mix", pilots=PilotConfig.load(), world=world, mix=roles, **kw)


def test_mixed_traffic_flies_each_agent_by_its_own_planner(airport, rules, params, costmap):
    from sitl.traffic.pilots import PilotConfig
    mixed = _mixed(airport, rules, params, costmap, ("sorts", "pattern", "pattern"))
    assert mixed.label == "sorts:1,pattern:2"
    ep = run_episode(mixed, 3, 31, 0)
    kinds = {a["id"]: a["planner"] for a in ep["agents"]}
    assert kinds == {"A1": "sorts", "A2": "pattern", "A3": "pattern"}
    by_id = {a["id"]: a for a in ep["agents"]}
    assert by_id["A1"]["steps"] > 0 and by_id["A2"]["steps"] == 0 and by_id["A3"]["steps"] == 0
    # the pilots are the all-pilot run's pilots: same spawn, same style (same first seconds)
    pilots = Setup(airport=airport, rules=rules, params=params, config=SelfPlayConfig.load(), costmap=costmap,
                   planner="pattern", pilots=PilotConfig.load())
    alone = {a["id"]: a for a in run_episode(pilots, 3, 31, 0)["agents"]}
    for ident in ("A2", "A3"):
        assert alone[ident]["spawn_bearing_deg"] == by_id[ident]["spawn_bearing_deg"]
        assert alone[ident]["track"][:3] == by_id[ident]["track"][:3]


def test_a_mixed_summary_has_a_row_per_planner_with_intervals(airport, rules, params, costmap):
    from sitl.experiments.report import table_markdown
    results = run_episodes(_mixed(airport, rules, params, costmap, ("sorts", "pattern", "pattern")), 3, 2, 8)
    sorts = summarise(results, "sorts:1,pattern:2", 3, 8, 1.0, only="sorts")
    pattern = summarise(results, "sorts:1,pattern:2", 3, 8, 1.0, only="pattern")
    assert sorts["agent_flights"] == 2 and pattern["agent_flights"] == 4
    assert sorts["planner"] == "sorts" and pattern["decisions"] == 0
    lo, hi = pattern["ci95"]["success"]
    assert 0.0 <= lo <= pattern["success"] <= hi <= 1.0
    sorts["mix"] = pattern["mix"] = "sorts:1,pattern:2"
    overall = summarise(results, "sorts:1,pattern:2", 3, 8, 1.0)
    assert overall["agent_flights"] == 6
    text = table_markdown([dict(overall, by_planner={"sorts": sorts, "pattern": pattern})])
    assert "SoRTS, 1 of mix sorts:1,pattern:2" in text and "Human (pattern pilots), 2 of mix" in text


def test_pairs_are_counted_per_pair_with_who_gave_way():
    from sitl.experiments.selfplay import pair_summary
    ep = {"agents": [{"id": "A1", "planner": "sorts"}, {"id": "A2", "planner": "pattern"},
                     {"id": "A3", "planner": "pattern"}],
          "pairs": [{"a": "A1", "b": "A2", "volume": "los", "t": 5.0, "distance_m": 150.0,
                     "gives_way": ["A2"], "rule": "converging"},
                    {"a": "A2", "b": "A3", "volume": "los", "t": 9.0, "distance_m": 120.0,
                     "gives_way": ["A2", "A3"], "rule": "head-on"},
                    {"a": "A1", "b": "A2", "volume": "nmac", "t": 6.0, "distance_m": 100.0,
                     "gives_way": ["A1"], "rule": "lower on approach"}]}
    p = pair_summary([ep, ep])
    assert p["los"]["pairs"] == 4
    assert p["los"]["by_pair"] == {"pattern-sorts": 2, "pattern-pattern": 2}
    assert p["los"]["gives_way"] == {"pattern": 6}
    assert p["nmac"]["gives_way"] == {"sorts": 2} and p["nmac"]["rules"] == {"lower on approach": 2}


def test_turbulence_reaches_every_aircraft_of_a_jsbsim_episode(airport, rules, params, costmap):
    from companion.airspace.arrivals import ring_arrival
    from sitl.experiments.selfplay import _jsbsim_aircraft
    from sitl.vehicle.aircraft_params import AircraftParams
    setup = Setup(airport=airport, rules=rules, params=params, config=SelfPlayConfig.load(), costmap=costmap,
                  planner="sorts", world="jsbsim",
                  aircraft=AircraftParams.load(), turbulence="light")
    start = ring_arrival(airport, 1.0, 10000.0, 450.0, 45.0)
    v = _jsbsim_aircraft(setup, "A1", start, (3.0, 4.0), 1, 0, 0)
    try:
        f = v.fdm.fdm
        assert f["atmosphere/turbulence/milspec/severity"] == 2
        assert f["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] == pytest.approx(units.m_to_ft(5.0))
    finally:
        v.close()


def test_a_mavlink_world_episode_lands_the_companions_aircraft_and_it_sees_the_landing(
        tmp_path, airport, rules, params, costmap):
    """`--world mavlink`: A1 is flown by a `companion run` process over loopback
    MAVLink among in-process SoRTS traffic, in lockstep. Seed 21, episode 1,
    where A1 stopped last (on an idle machine): the episode lingers until its
    companion has seen the stop and the disarm (it ended LANDING, not LANDED,
    before). Who stops last is not asserted: the companion's planner has a
    wall-clock budget, so a loaded machine may fly it otherwise; LANDED must
    hold whichever it is."""
    from companion.aircraft import ApproachProfile, Performance
    from companion.sorts import DEFAULT_SORTS_PARAMS
    from sitl.vehicle.aircraft_params import AircraftParams
    costmap_file = tmp_path / "costmap.npz"
    costmap.save(costmap_file)
    setup = Setup(airport=airport, rules=rules, params=params.for_aircraft(Performance.load(), ApproachProfile.load()),
                  config=SelfPlayConfig.load(), costmap=costmap, planner="sorts", world="mavlink", aircraft=AircraftParams.load(),
                  companions=1, work_dir=tmp_path, costmap_file=costmap_file,
                  params_file=DEFAULT_SORTS_PARAMS)
    ep = run_episode(setup, 2, 21, 1)
    agents = {a["id"]: a for a in ep["agents"]}
    assert agents["A1"]["flown_by"] == "companion" and agents["A2"]["flown_by"] == "in-process"
    assert all(a["outcome"] == "success" and not a["los"] and not a["nmac"] for a in agents.values()), \
        {k: a["outcome"] for k, a in agents.items()}
    summary = json.loads((tmp_path / "companions" / "s21_e001_A1" / "summary.json").read_text())
    assert summary["state"] == "LANDED", summary["states"][-2:]
    assert summary["failsafes"] == 0 and summary["decisions"] > 10
    td = agents["A1"]["touchdown"]
    assert td["runway"] == ep["runway"] and abs(td["off_centreline_m"]) < 10 and td["past_threshold_m"] > 0
