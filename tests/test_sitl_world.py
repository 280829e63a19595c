"""The SITL world in-process: ADS-B receiver imperfections, the outputs of a
scenario run, traffic handing over to the AUTO landing."""
import csv
import json
import math
from dataclasses import replace

import numpy as np

from companion.trajair import read_trajair_file, to_local_track
from sitl.mavlink.adsb import AdsbConfig, AdsbReceiver, TrafficReport
from sitl.clock import ClockConfig
from sitl.scenario import load_scenario
from sitl.simulation import Simulation


def report(t, lat=40.8, lon=-79.9):
    return TrafficReport(t, lat, lon, 900.0, 1.0, 45.0, 0.0)


def feed(rx, seconds, dt=0.05, start=0.0, ident="T1"):
    t = start
    while t < start + seconds - 1e-9:
        rx.observe(t, ident, report(t, lat=40.8 + t * 1e-5))
        t = round(t + dt, 6)
    return t


def heard_each_second(rx, seconds, ident="T1"):
    """Report once a second for `seconds`; (second, when heard, report) for
    each second the receiver's table holds the target."""
    out = []
    for k in range(seconds):
        rx.observe(float(k), ident, report(float(k)))
        entry = rx.table(float(k)).get(ident)
        if entry is not None:
            out.append((k, *entry))
    return out


def test_adsb_receiver_rate_latency_noise_dropouts_and_staleness():
    # perfect receiver: heard about once a second, 0.5 s late
    rx = AdsbReceiver(AdsbConfig(rate_hz=1.0, latency_s=0.5), np.random.default_rng(1))
    heard = []
    t = 0.0
    while t < 20.0:
        rx.observe(t, "T1", report(t, lat=40.8 + t * 1e-5))
        table = rx.table(t)
        if table and (not heard or table["T1"][0] != heard[-1][0]):
            heard.append(table["T1"])
        t = round(t + 0.05, 6)
    assert 19 <= len(heard) <= 21
    for when, r in heard[1:]:
        assert abs((when - r.t) - 0.5) < 0.06          # the report is half a second old
    # noise: positions scatter with the configured sigma
    rx = AdsbReceiver(AdsbConfig(position_noise_m=10.0), np.random.default_rng(2))
    lats = [r.lat for _, _, r in heard_each_second(rx, 400)]
    sigma_m = np.std(np.array(lats) - 40.8) * 111_000
    assert 7.0 < sigma_m < 13.0
    # dropouts: some squitters are lost, so tslc grows; a silent target goes stale after 5 s
    rx = AdsbReceiver(AdsbConfig(dropout=0.5), np.random.default_rng(3))
    ages = [k - when for k, when, _ in heard_each_second(rx, 200)]
    assert max(ages) >= 2 and 0.3 < ages.count(0) / len(ages) < 0.7
    t = feed(rx, 1.0, start=300.0)
    assert "T1" in rx.table(t)
    assert "T1" not in rx.table(t + 5.5)                 # nothing heard for 5 s: dropped


def test_scenario_run_writes_consistent_outputs_and_traffic_lands(tmp_path):
    sc = load_scenario()
    sc = replace(sc, aircraft=tuple(a for a in sc.aircraft if a.controller != "mavlink"))
    sim = Simulation(sc, tmp_path, ClockConfig(speedup=None))
    summary = sim.run()
    by_id = {a["id"]: a for a in summary["aircraft"]}
    assert set(by_id) == {"T1", "T2"}
    for a in by_id.values():                            # both traffic aircraft land on 26
        assert a["outcome"] == "landed", a
        assert a["touchdown"]["runway"] == "26" and a["touchdown"]["sink_fpm"] < 600
        assert any(e == "short final: AUTO landing" for _, e in a["events"])
        assert a["nmac_s"] == 0
    with (tmp_path / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["id"] for r in rows} == {"T1", "T2"}
    t1 = [r for r in rows if r["id"] == "T1"]
    assert [int(r["t_s"]) for r in t1[:5]] == [0, 1, 2, 3, 4]          # 1 Hz
    table = read_trajair_file(tmp_path / "trajair" / f"{sc.name}.txt")
    tracks = table.tracks()
    assert len(tracks) == 2
    frames, xyz, wind = tracks[1]
    local = to_local_track(sc.airport.trajair_frame, xyz)
    first = t1[0]
    assert math.hypot(local[0, 0] - float(first["east_m"]), local[0, 1] - float(first["north_m"])) < 1.0
    assert abs(wind[0, 0] + 4.1) < 0.3 and abs(wind[0, 1]) < 0.5   # 8 kt from 250: a tailwind along +x (08)
    assert (tmp_path / "tracks.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "summary.json").read_text())["runway"] == "26"


def test_selfplay_in_the_jsbsim_world_lands_every_agent(tmp_path):
    import subprocess
    import sys
    from sitl_harness import ROOT
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "selfplay", "--world", "jsbsim",
                          "--agents", "2", "--episodes", "1", "--jobs", "1", "--social", "cv",
                          "--seed", "7", "--out", str(tmp_path)],
                         cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["world"] == "jsbsim" and summary["success"] == 1.0
    episode = json.loads((tmp_path / "episodes.jsonl").read_text().splitlines()[0])
    for agent in episode["agents"]:            # through the gate, then the AUTO landing to a stop
        assert agent["touchdown"] is not None and agent["crash"] is None
        assert agent["touchdown"]["runway"] == episode["runway"]


def test_sorts_traffic_plans_with_the_cached_cost_map_built_once(tmp_path, monkeypatch, costmap):
    """A scenario's SoRTS traffic loads the cost map kept for the airport's
    files: a second start of the SITL does not build it again."""
    from companion.sorts import CostMap
    builds = []
    monkeypatch.setattr(CostMap, "build", staticmethod(lambda *a, **k: builds.append(a) or costmap))
    monkeypatch.chdir(tmp_path)                        # the cache (runs/cache) in the test's folder
    sc = load_scenario()
    sc = replace(sc, aircraft=tuple(replace(a, controller="sorts") for a in sc.aircraft if a.controller != "mavlink"))
    for run in ("first", "second"):
        sim = Simulation(sc, tmp_path / run, ClockConfig(speedup=None))
        ctx = sim._planning[1]
        assert np.array_equal(ctx.costmap.grid, costmap.grid)
    assert len(builds) == 1 and len(list((tmp_path / "runs" / "cache").glob("costmap-*.npz"))) == 1


def test_the_simulation_flies_with_the_files_it_is_given(tmp_path, monkeypatch, costmap):
    """`sitl run --params/--pattern-rules/--pilots`: the SoRTS traffic plans
    with the planner file given and flies the pattern file given, and the
    pattern pilots draw their styles from the pilots file given (they used
    to reload the shipped ones whatever was asked for)."""
    from companion.airspace.airport import DEFAULT_PATTERN_RULES, PatternRules
    from companion.sorts import DEFAULT_SORTS_PARAMS, CostMap
    from sitl.simulation import SimulationFiles
    from sitl.traffic.pilots import DEFAULT_PILOTS
    monkeypatch.setattr(CostMap, "build", staticmethod(lambda *a, **k: costmap))
    monkeypatch.chdir(tmp_path)
    params = tmp_path / "sorts.toml"
    params.write_text(DEFAULT_SORTS_PARAMS.read_text().replace("c1 = 2.0", "c1 = 2.5"))
    rules = tmp_path / "pattern.toml"
    rules.write_text(DEFAULT_PATTERN_RULES.read_text().replace("downwind_offset_nm = 0.75", "downwind_offset_nm = 1.0"))
    pilots = tmp_path / "pilots.toml"
    pilots.write_text(DEFAULT_PILOTS.read_text())
    sc = load_scenario()
    sc = replace(sc, aircraft=tuple(replace(a, controller="sorts") for a in sc.aircraft if a.controller != "mavlink"))
    sim = Simulation(sc, tmp_path / "run", ClockConfig(speedup=None),
                     files=SimulationFiles(pattern_rules=rules, planner_params=params, pilots=pilots))
    ctx = sim._planning[1]
    assert ctx.params.mcts.c1 == 2.5 and ctx.params.source == str(params)
    assert ctx.rules == PatternRules.load(rules) and ctx.rules != PatternRules.load()
    shipped = Simulation(sc, tmp_path / "shipped", ClockConfig(speedup=None))
    assert shipped._planning[1].params.mcts.c1 == 2.0


def test_sitl_run_refuses_a_planner_file_that_is_not_there(tmp_path, capsys):
    from cli_harness import run
    from sitl.cli import main
    code, err = run(main, capsys, "run", "--fast", "--duration", "5", "--params", tmp_path / "none.toml",
                    "--out", tmp_path / "run")
    assert code == 2 and "none.toml" in err, err
