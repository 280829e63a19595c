"""The `sitl` command: the simulator's experiments."""
from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path

from tqdm import tqdm

from companion.aircraft import DEFAULT_RESPONSE
from companion.airport import DEFAULT_AIRPORT, DEFAULT_PATTERN_RULES, PatternRules, load_airport
from companion.arrivals import ring_capacity
from companion.errors import UsageError
from companion.cli_util import (aircraft_ids, compass_degrees, fraction, nonnegative_float, nonnegative_int, port_number,
                                positive_float, positive_int, run_main, seconds_upto, setup_logging)
from companion.aircraft import ApproachProfile, Performance
from companion.sorts import load_planner_params, CostMap
from companion.app.costmap_cache import load_cached
from companion.sorts import make_social
from companion.sorts import DEFAULT_SORTS_PARAMS

from sitl.experiments.config import DEFAULT_SELFPLAY, SelfPlayConfig
from sitl.vehicle.aircraft_params import DEFAULT_AIRCRAFT, AircraftParams
from sitl.scenario import DEFAULT_SCENARIO
from sitl.traffic.avoidance import DEFAULT_AVOIDANCE, AvoidanceParams
from sitl.traffic.pilots import DEFAULT_PILOTS, PilotConfig
from sitl.experiments.backends import BACKENDS
from sitl.experiments.compare import attach_versus_sorts
from sitl.experiments.report import pick_episodes_to_plot, plot_episode, table_markdown, PLANNER_LABELS
from sitl.experiments.run_folder import ARCHIVE, RunFolder, archive_run, code_digest, file_digest, runtime_versions
from sitl.experiments.selfplay import PILOTS, Setup, iter_episodes, now, pair_summary, summarise
from sitl.mavlink.relay import MAX_DELAY_S

log = logging.getLogger("sitl")
PLANNERS = ("sorts", "ablation", "daa", *PILOTS)
SOCIAL = ("sorts", "ablation")          # the planners that use the social module


MAX_RANGE = 10_000


def _agent_counts(text: str) -> list[int]:
    return _int_list(text, 2, "agent counts of 2 or more, like 2 or 2-5 or 2,3")


def _int_list(text: str, minimum: int = 1, what: str = "agent counts like 2 or 2-5 or 2,3") -> list[int]:
    bad = argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    out = []
    try:
        for part in text.split(","):
            if "-" in part:
                lo, hi = part.split("-", 1)
                if int(hi) - int(lo) > MAX_RANGE:     # checked before the range is built
                    raise UsageError(part)
                out.extend(range(int(lo), int(hi) + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise bad from None
    if not out or any(n < minimum for n in out):
        raise bad
    return out


def _index_list(text: str) -> list[int]:
    return _int_list(text, 0, "primitive indices like 0,140 or 0-6")


def _planner_list(text: str) -> list[str]:
    names = [p.strip() for p in text.split(",") if p.strip()]
    bad = [p for p in names if p not in PLANNERS]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"planner must be one of {', '.join(PLANNERS)} "
                                         f"(comma-separated for several), got {text!r}")
    return names


def _mix(text: str) -> tuple[str, ...]:
    """'sorts:1,pattern:3' -> ('sorts', 'pattern', 'pattern', 'pattern')."""
    bad = argparse.ArgumentTypeError(f"expected a mix like sorts:1,pattern:3 (planners {', '.join(PLANNERS)}), "
                                     f"got {text!r}")
    roles: list[str] = []
    for part in text.split(","):
        name, _, count = part.strip().partition(":")
        if name not in PLANNERS or not count.strip().isdigit() or int(count) < 1 or name in roles:
            raise bad
        roles += [name] * int(count)
    if len(roles) < 2:
        raise argparse.ArgumentTypeError(f"a mix needs at least 2 agents, got {text!r}")
    return tuple(roles)


def _backend_args(p, what: str) -> None:
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help=f"where the {what} run: local (this machine's processes, --jobs of them) or ray "
                        "(Ray tasks: a local Ray instance of --jobs CPUs, or the cluster at --address); "
                        "the output is the same for the same seed")
    p.add_argument("--address", metavar="ADDR",
                   help="--backend ray: the cluster's head HOST:PORT, ray://HOST:PORT, or auto (the "
                        "cluster this machine is part of)")


def _check_backend(args) -> None:
    """Refuse a backend choice before any set-up work."""
    if args.address is not None and args.backend != "ray":
        raise UsageError("--address is for --backend ray")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="sitl", description="SoRTS simulator and experiments")
    ap.add_argument("-v", "--verbose", action="store_true")
    sub = ap.add_subparsers(dest="command", required=True)
    sp = sub.add_parser("selfplay", help="the paper's self-play experiment")
    sp.add_argument("--planner", type=_planner_list,
                    help="sorts | ablation | daa (reference following with DO-365 DAA bands) | "
                         "pattern (rule-based pilots: the 'Human' row) | pattern-avoid (the pilots with "
                         "ArduPlane's ADS-B avoidance), or several comma-separated (default sorts)")
    sp.add_argument("--agents", type=_agent_counts, help="agents per episode: 2, 2-5 or 2,4 (default 2)")
    sp.add_argument("--mix", type=_mix, metavar="PLANNER:N,...",
                    help="mixed traffic in one episode, e.g. sorts:1,pattern:3 (A1 flown by SoRTS, "
                         "A2-A4 by pattern pilots); reported per planner, losses per pair with who "
                         "had to give way")
    sp.add_argument("--episodes", type=int, default=100)
    sp.add_argument("--seed", type=int, default=0)
    sp.add_argument("--world", choices=("kinematic", "jsbsim", "mavlink"), default="kinematic",
                    help="kinematic (the primitives flown exactly), jsbsim (c172p flight dynamics "
                         "and the guided autopilot; landings handed to the AUTO landing), or mavlink "
                         "(jsbsim, with agents A1..An flown by companion processes over loopback MAVLink)")
    sp.add_argument("--companions", type=int, default=1,
                    help="mavlink world: how many agents (A1, A2, ...) companion processes fly (default 1)")
    sp.add_argument("--autopilot", metavar="NAME", default="sitl",
                    help="mavlink world: who flies the companions' aircraft: sitl (the SITL's guided autopilot) "
                         "or arduplane[:PATH] (ArduPilot's ArduPlane SITL firmware, PATH defaulting to "
                         "$ARDUPLANE_SITL; the companions then plan with the aircraft file's "
                         "[performance.arduplane] response)")
    sp.add_argument("--aircraft-params", type=Path, default=DEFAULT_AIRCRAFT,
                    help="the jsbsim world's aircraft file")
    sp.add_argument("--turbulence", choices=("none", "light", "moderate", "severe"), default="none",
                    help="jsbsim world: Dryden turbulence (continuous gusts) scaled by each episode's wind")
    sp.add_argument("--out", type=Path, default=Path("runs/selfplay"))
    sp.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                    help="episodes run in parallel processes (default: one per CPU; "
                         "results do not depend on it)")
    _backend_args(sp, "episodes")
    sp.add_argument("--resume", action="store_true",
                    help="carry on a stopped run in --out: keep its finished episodes, fly the rest "
                         "(refused if the run's settings, inputs or code differ)")
    sp.add_argument("--plots", type=nonnegative_int, default=4, help="episodes to plot per run")
    sp.add_argument("--airport", type=Path, default=DEFAULT_AIRPORT)
    sp.add_argument("--pattern-rules", type=Path, default=DEFAULT_PATTERN_RULES)
    sp.add_argument("--params", type=Path, default=DEFAULT_SORTS_PARAMS, help="planner parameters")
    sp.add_argument("--config", type=Path, default=DEFAULT_SELFPLAY, help="experiment parameters")
    sp.add_argument("--costmap", type=Path, help="a cost map file (default: built from the airport)")
    sp.add_argument("--pilots", type=Path, default=DEFAULT_PILOTS, help="pattern-pilot parameters")
    sp.add_argument("--avoidance", type=Path, default=DEFAULT_AVOIDANCE,
                    help="ArduPlane's AVD_* parameters for pattern-avoid")
    sp.add_argument("--social", choices=("learned", "cv"),
                    help="the planners' social module (default: params' [social] model)")
    tf = sub.add_parser("traffic", help="pattern pilots alone: continuous arrivals and departures")
    tf.add_argument("--aircraft", type=int, default=6, help="most aircraft airborne at once")
    tf.add_argument("--hours", type=positive_float, default=2.0)
    tf.add_argument("--seed", type=int, default=0)
    tf.add_argument("--wind-from", type=compass_degrees, default=250.0, help="deg, where the wind blows from")
    tf.add_argument("--wind-kt", type=nonnegative_float, default=8.0)
    tf.add_argument("--gust-kt", type=nonnegative_float, default=3.0, help="gust standard deviation (0: steady)")
    tf.add_argument("--departures", type=fraction, default=0.3, help="fraction of new aircraft departing")
    tf.add_argument("--out", type=Path, default=Path("runs/traffic"))
    tf.add_argument("--airport", type=Path, default=DEFAULT_AIRPORT)
    tf.add_argument("--pattern-rules", type=Path, default=DEFAULT_PATTERN_RULES)
    tf.add_argument("--pilots", type=Path, default=DEFAULT_PILOTS)
    gd = sub.add_parser("gen-data", help="synthetic TrajAir-format traffic flown by pattern pilots")
    gd.add_argument("--hours", type=positive_float, required=True, help="hours of scenes to generate")
    gd.add_argument("--seed", type=int, default=0)
    gd.add_argument("--out", type=Path, required=True)
    gd.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    _backend_args(gd, "scenes")
    gd.add_argument("--airport", type=Path, default=DEFAULT_AIRPORT)
    gd.add_argument("--pattern-rules", type=Path, default=DEFAULT_PATTERN_RULES)
    gd.add_argument("--pilots", type=Path, default=DEFAULT_PILOTS)
    rn = sub.add_parser("run", help="the JSBSim SITL on its own: MAVLink endpoints for companions")
    rn.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    pace = rn.add_mutually_exclusive_group()
    pace.add_argument("--realtime", action="store_true", help="sim time = wall time (the default)")
    pace.add_argument("--speedup", type=float, help="run X times faster than real time")
    pace.add_argument("--fast", action="store_true", help="as fast as the CPU allows")
    rn.add_argument("--lockstep", action="store_true",
                    help="advance each sim second only after a HEARTBEAT from every companion")
    rn.add_argument("--lockstep-timeout", type=float, metavar="S",
                    help="lockstep: wall s a silent companion is waited for before its aircraft "
                         "flies on without it (default 10; it is waited for again once heard)")
    rn.add_argument("--duration", type=float, help="override the scenario's duration_s")
    rn.add_argument("--seed", type=int, help="override the scenario's seed (turbulence, pilots' styles, ADS-B noise)")
    rn.add_argument("--crowd", type=int, metavar="N",
                    help="N aircraft holding around the field, heard as ADS-B (override the scenario's [crowd])")
    rn.add_argument("--endpoint", action="append", metavar="[ID=]URL",
                    help="override a MAVLink aircraft's URL (the first one, or ID's); repeatable")
    rn.add_argument("--autopilot", action="append", metavar="[ID=]NAME",
                    help="who flies a MAVLink aircraft (the first one, or ID's): sitl (the SITL's own guided "
                         "autopilot) or arduplane[:PATH] (ArduPilot's ArduPlane SITL firmware; PATH defaults "
                         "to $ARDUPLANE_SITL); repeatable")
    rn.add_argument("--pattern-rules", type=Path, default=DEFAULT_PATTERN_RULES,
                    help="the FAA pattern the traffic flies (default params/pattern.toml)")
    rn.add_argument("--params", type=Path, default=DEFAULT_SORTS_PARAMS,
                    help="the planner parameters of in-process SoRTS traffic (default params/sorts.toml)")
    rn.add_argument("--pilots", type=Path, default=DEFAULT_PILOTS,
                    help="the pattern pilots' styles (default params/pilots.toml)")
    rn.add_argument("--out", type=Path, help="output folder (default runs/sitl/NAME-TIME)")
    rn.add_argument("--keep-running", action="store_true",
                    help="run for the whole duration even when every aircraft is done")
    bn = sub.add_parser("bench", help="real-time factor of the JSBSim world, 1 and 6 aircraft")
    bn.add_argument("--sim-seconds", type=positive_float, default=300.0)
    bn.add_argument("--aircraft", type=_int_list, default=[1, 6])
    rl = sub.add_parser("relay", help="a bad UDP link between the SITL and a companion: loss, delay, jitter, "
                                      "duplication, reordering, outages")
    rl.add_argument("--listen", type=port_number, required=True, metavar="PORT",
                    help="where the SITL sends (sitl run --endpoint udpout:127.0.0.1:PORT)")
    rl.add_argument("--forward", type=port_number, required=True, metavar="PORT",
                    help="where the companion listens (companion run --connect udpin:127.0.0.1:PORT)")
    rl.add_argument("--loss", type=fraction, default=0.0, help="probability a datagram is lost (each way)")
    rl.add_argument("--delay", type=seconds_upto(MAX_DELAY_S), default=0.0, metavar="S", help="added latency (each way)")
    rl.add_argument("--jitter", type=seconds_upto(MAX_DELAY_S), default=0.0, metavar="S", help="plus a uniform 0..S")
    rl.add_argument("--duplicate", type=fraction, default=0.0, help="probability a datagram is sent twice")
    rl.add_argument("--reorder", type=fraction, default=0.0, help="probability one is held back 50 ms")
    rl.add_argument("--outage-every", type=positive_float, metavar="S", help="cut the link every S seconds ...")
    rl.add_argument("--outage-for", type=positive_float, default=10.0, metavar="S",
                    help="... for this long (default 10)")
    rl.add_argument("--seed", type=int, default=0)
    rl.add_argument("--duration", type=positive_float, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    ls = sub.add_parser("link-sweep", help="the companion flown through each link impairment, several flights "
                                           "each: landing rate and closest approach")
    ls.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    ls.add_argument("--flights", type=int, default=3, help="flights per impairment (seeds SEED..SEED+N-1)")
    ls.add_argument("--seed", type=int, default=1)
    ls.add_argument("--speedup", type=float, default=8.0, help="the SITL's pace (no lockstep)")
    ls.add_argument("--cases", help="comma-separated impairment names (default: all; see docs/figures.md)")
    ls.add_argument("--max-wall", type=positive_float, default=600.0, metavar="S", help="give up on a flight after S s")
    ls.add_argument("--out", type=Path, default=Path("runs/link-sweep"))
    ld = sub.add_parser("landings", help="AUTO landings from a final approach in a set of winds")
    ld.add_argument("--runway", default="26")
    ld.add_argument("--final-nm", type=float, default=3.0)
    ld.add_argument("--turbulence", choices=("none", "light", "moderate", "severe"), default="none")
    ld.add_argument("--seeds", type=positive_int, default=1, metavar="N",
                    help="fly every wind N times, each with its own turbulence (gusts) seed 1..N")
    ld.add_argument("--airport", type=Path, default=DEFAULT_AIRPORT)
    ld.add_argument("--aircraft-params", type=Path, default=DEFAULT_AIRCRAFT)
    pf = sub.add_parser("primitive-fidelity",
                        help="fly every primitive through the guided autopilot in JSBSim; errors against the planner")
    pf.add_argument("--params", type=Path, default=DEFAULT_SORTS_PARAMS, help="planner parameters (the primitives)")
    pf.add_argument("--aircraft-params", type=Path, default=DEFAULT_AIRCRAFT)
    pf.add_argument("--airport", type=Path, default=DEFAULT_AIRPORT)
    pf.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    pf.add_argument("--ideal", action="store_true",
                    help="predict with the ideal primitives (no aircraft response, every primitive flyable)")
    pf.add_argument("--actions", type=_index_list, help="only these primitive indices (e.g. 0,140,203)")
    pf.add_argument("--fit", action="store_true",
                    help="also fit the response's time constants to the flights (for the aircraft file)")
    pf.add_argument("--out", type=Path, default=Path("runs/fidelity"),
                    help="folder for runs.jsonl (one line per flown primitive) and summary.json")
    pf.add_argument("--autopilot", metavar="NAME", default="sitl",
                    help="who flies the primitives: sitl (the SITL's guided autopilot) or arduplane[:PATH] (the "
                         "ArduPlane SITL firmware, the targets sent as the companion sends them over MAVLink)")
    pf.add_argument("--response", metavar="NAME", default=DEFAULT_RESPONSE,
                    help="predict with this response of the aircraft file: default ([performance]) or NAME "
                         "([performance.NAME], e.g. arduplane)")
    pf.add_argument("--from", dest="runs_from", type=Path, metavar="RUNS_JSONL",
                    help="fly nothing: score the flights of an earlier run (its runs.jsonl) against this "
                         "prediction (another --response, --ideal, or --fit again)")
    at = sub.add_parser("autotune", help="ArduPlane's AUTOTUNE flown on the aircraft file's model by the "
                                         "ArduPlane SITL firmware; prints the tuned gains as parameter lines")
    at.add_argument("--autopilot", metavar="arduplane[:PATH]", default="arduplane",
                    help="the firmware (PATH defaults to $ARDUPLANE_SITL)")
    at.add_argument("--aircraft-params", type=Path, default=DEFAULT_AIRCRAFT)
    at.add_argument("--airport", type=Path, default=DEFAULT_AIRPORT)
    at.add_argument("--level", type=int, default=3, help="AUTOTUNE_LEVEL 1..10 (3: a docile tune, the default)")
    at.add_argument("--roll-s", type=float, default=600.0, help="sim s of roll reversals (one every 4 s)")
    at.add_argument("--pitch-s", type=float, default=400.0, help="sim s of pitch reversals (one every 2 s)")
    at.add_argument("--throttle", type=float, default=0.7, help="the steady throttle held, 0..1")
    at.add_argument("--out", type=Path, help="keep the firmware's folder here (default: a temporary one)")
    cp = sub.add_parser("compare", help="two self-play runs of the same seed, paired episode by episode: "
                                        "the difference in success, LoS and NMAC, its interval and p-value")
    cp.add_argument("a", type=Path, help="run folder A (summary.json, episodes.jsonl)")
    cp.add_argument("b", type=Path, help="run folder B")
    cp.add_argument("--resamples", type=int, default=10000, help="bootstrap resamples over episodes")
    cp.add_argument("--agents", metavar="A2,A3,...", type=aircraft_ids,
                    help="pair only these aircraft of every episode (e.g. the pilots A2-A4 of a mixed run "
                         "against the same pilots of an all-pilot run)")
    cp.add_argument("--out", type=Path, help="also write the table (and FILE.json) here")
    ar = sub.add_parser("archive", help="finished self-play runs kept small for a repository: summary, "
                                        "manifest and episodes without their tracks, gzipped")
    ar.add_argument("runs", type=Path, nargs="+", help="run folders (summary.json, run.json, episodes.jsonl)")
    ar.add_argument("--into", type=Path, required=True, help="folder the archives go in, one per run")
    tb = sub.add_parser("table", help="merge summary.json files into the paper-layout table")
    tb.add_argument("summaries", type=Path, nargs="+", help="summary.json files or run folders")
    tb.add_argument("--out", type=Path, help="write the table here (default: print it)")
    tb.add_argument("--plot", type=Path, metavar="PNG",
                    help="also draw success, NMAC and well clear against the number of agents, with intervals")
    return ap


def cmd_selfplay(args) -> int:
    if args.mix and (args.planner or args.agents):
        raise UsageError("--mix names the planners and the agent count: give it without --planner and --agents")
    if args.mix and args.world == "mavlink":
        raise UsageError("--mix flies in the kinematic and jsbsim worlds, not --world mavlink")
    if args.turbulence != "none" and args.world == "kinematic":
        raise UsageError("--turbulence needs flight dynamics: add --world jsbsim")
    _check_backend(args)
    args.planner = args.planner or ["sorts"]
    args.agents = [len(args.mix)] if args.mix else (args.agents or [2])
    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    if args.world == "mavlink":
        if any(p in PILOTS for p in args.planner):
            raise UsageError("--world mavlink: a companion flies a planner (sorts, ablation or daa), not a pilot")
        if args.companions < 1 or args.companions > min(args.agents):
            raise UsageError(f"--companions must be within 1..{min(args.agents)} (the fewest --agents), "
                             f"got {args.companions}")
        if args.social:
            raise UsageError("--social does not reach the companion processes in the mavlink world: "
                             "give --params a planner file that sets [social] model")
    elif args.autopilot != "sitl":
        raise UsageError("--autopilot flies the companions' aircraft: add --world mavlink")
    binary = _firmware(args.autopilot, AircraftParams.load(args.aircraft_params))
    autopilot = "arduplane" if binary is not None else "sitl"
    if binary is not None:
        Performance.load(args.aircraft_params, "arduplane")     # the companions' response: there
    airport = load_airport(args.airport)
    rules = PatternRules.load(args.pattern_rules)
    params = load_planner_params(args.params)
    if args.social:
        params = replace(params, social_model=args.social)
    config = SelfPlayConfig.load(args.config)
    room = ring_capacity(config.min_bearing_separation)
    if room is not None and max(args.agents) > room:
        given = f"--mix {','.join(f'{p}:{args.mix.count(p)}' for p in dict.fromkeys(args.mix))}" if args.mix \
            else f"--agents {max(args.agents)}"
        raise UsageError(f"{given}: {max(args.agents)} agents; at most {room} fit on the spawn ring "
                         f"{math.degrees(config.min_bearing_separation):.0f} deg apart ({config.source})")
    pilots = PilotConfig.load(args.pilots)
    # built from the airport once and kept in runs/cache (it is the same map every time)
    costmap = CostMap.load(args.costmap, airport, params.costmap) if args.costmap else \
        load_cached(airport, args.pattern_rules, args.params, params.costmap)
    runs = [(p, n) for n in args.agents for p in args.planner]
    single = len(runs) == 1
    if any(p in SOCIAL for p in (args.mix or args.planner)):
        make_social(params, airport)          # fail now, with a clear message, if weights are missing
    summaries, episodes, outs = [], [], []
    for planner, agents in runs:
        tag = f"{planner}-{params.social_model}" if planner in SOCIAL else planner
        out = args.out if single else args.out / f"{tag}_{agents}"
        out.mkdir(parents=True, exist_ok=True)
        costmap_file = None
        if args.world == "mavlink":          # the companions load the very map the in-process planners use
            costmap_file = (args.out / "costmap.npz").resolve()
            costmap.save(costmap_file)
        # on c172p dynamics the planners know the type: what it can fly, how it responds
        run_params = (params if args.world == "kinematic"
                      else params.for_aircraft(Performance.load(args.aircraft_params),
                                               ApproachProfile.load(args.aircraft_params)))
        setup = Setup(airport, rules, run_params, config, costmap, "mix" if args.mix else planner, pilots,
                      args.world, AircraftParams.load(args.aircraft_params) if args.world != "kinematic" else None,
                      args.companions, out.resolve(), costmap_file, args.params.resolve(),
                      mix=args.mix, turbulence=args.turbulence, avoidance=AvoidanceParams.load(args.avoidance),
                      autopilot=autopilot, autopilot_path=binary)
        folder = RunFolder(out, _manifest(args, setup, planner, agents, params))
        done = folder.start(args.resume, args.episodes)
        todo = [e for e in range(args.episodes) if e not in done]
        t0 = now()
        with tqdm(total=args.episodes, initial=len(done), desc=f"{setup.label} x{agents}", unit="ep",
                  disable=None, file=sys.stderr) as bar:
            for ep in iter_episodes(setup, agents, todo, args.seed, args.jobs, bar.update,
                                    args.backend, args.address):
                done[ep["episode"]] = ep
                folder.add(ep, now() - t0)
        results = [done[e] for e in sorted(done)]
        folder.close(results)
        summary = _run_summary(results, setup, agents, args, params, folder.elapsed_before_s + now() - t0)
        summaries.append(summary)
        episodes.append({ep["episode"]: ep for ep in results})
        outs.append(out)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        (out / "table.md").write_text(table_markdown([summary]))
        title = f"mixed traffic {setup.label}" if args.mix else PLANNER_LABELS.get(planner, planner)
        for ep in pick_episodes_to_plot(results, args.plots):
            plot_episode(ep, airport, out / f"episode_{ep['episode']:03d}.png",
                         f"{title}, {agents} agents, episode {ep['episode']} (seed {args.seed})")
        for row in summary.get("by_planner", {}).values() or [summary]:
            who = f"{row['planner']} in {setup.label}" if args.mix else planner
            print(f"{who} x{agents}: success {100 * row['success']:.1f}%  "
                  f"LoS {100 * row['los']:.1f}%  timeout {100 * row['timeout']:.1f}%  "
                  f"offtrack {100 * row['offtrack']:.1f}%  NMAC {100 * row['nmac']:.1f}%  "
                  f"decision p50 {row['decision_ms_p50']} ms p99 {row['decision_ms_p99']} ms"
                  f"  -> {out}")
        los_pairs = summary["pairs"].get(config.los.name)
        if args.mix and los_pairs:
            print(f"  pairs that lost separation: {los_pairs['by_pair']}; had to give way: "
                  f"{los_pairs['gives_way']}")
    if not single:
        # each planner's difference from SoRTS on the same episodes, in its summary and the table
        attach_versus_sorts(list(zip(summaries, episodes, strict=True)))
        for out, summary in zip(outs, summaries, strict=True):
            if "versus_sorts" in summary:
                (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        (args.out / "table.md").write_text(table_markdown(summaries))
        print(f"table: {args.out / 'table.md'}")
    return 0


def _manifest(args, setup, planner: str, agents: int, params) -> dict:
    """What a run's episodes depend on: a resumed run must match it."""
    files = {"airport": args.airport, "pattern_rules": args.pattern_rules, "params": args.params,
             "config": args.config, "pilots": args.pilots, "avoidance": args.avoidance,
             "costmap": args.costmap}
    if args.world != "kinematic":
        files["aircraft_params"] = args.aircraft_params
    return {"planner": setup.label if setup.mix else planner, "agents": agents, "seed": args.seed,
            "world": args.world, "social": params.social_model if planner in SOCIAL or setup.mix else None,
            "mix": list(setup.mix) if setup.mix else None, "turbulence": args.turbulence,
            "companions": args.companions if args.world == "mavlink" else None,
            "autopilot": setup.autopilot if args.world == "mavlink" else None,
            "inputs": {k: file_digest(v) for k, v in files.items()}, "code": code_digest(),
            "versions": runtime_versions()}


def _run_summary(results, setup, agents: int, args, params, wall_s: float) -> dict:
    """summary.json of one run; a mixed run also gets one row per planner."""
    def one(only=None):
        s = summarise(results, setup.label, agents, args.seed, wall_s,
                      setup.config.runway_occupancy_s, args.world, only=only)
        s["jobs"] = args.jobs
        s["backend"] = args.backend
        s["social"] = params.social_model if s["planner"] in SOCIAL else None
        if args.world != "kinematic":
            s["turbulence"] = args.turbulence
        if setup.mix:
            s["mix"] = setup.label
        return s
    summary = one()
    if setup.mix:
        summary["by_planner"] = {k: one(k) for k in dict.fromkeys(setup.mix)}
    summary["pairs"] = pair_summary(results)
    return summary


def cmd_traffic(args) -> int:
    from collections import Counter

    import numpy as np

    from companion import units

    from sitl.experiments.report import plot_traffic
    from sitl.traffic.scenes import SceneSpec, run_scene
    if args.aircraft < 1 or args.hours <= 0 or not 0 <= args.departures <= 1:
        raise UsageError("--aircraft must be >= 1, --hours > 0 and --departures in [0, 1]")
    airport = load_airport(args.airport)
    rules = PatternRules.load(args.pattern_rules)
    pilots = PilotConfig.load(args.pilots)
    spec = SceneSpec(args.aircraft, args.hours * 3600.0, args.departures,
                     math.radians(args.wind_from), units.kt_to_mps(args.wind_kt),
                     units.kt_to_mps(args.gust_kt))
    r = run_scene(airport, rules, pilots, spec, np.random.default_rng(args.seed))
    ends = Counter(f.end for f in r.flights)
    summary = {"aircraft_max": args.aircraft, "hours": args.hours, "seed": args.seed,
               "runway": r.runway, "flights": len(r.flights), "ends": dict(ends),
               "go_arounds": r.go_arounds, "los_pairs": len(r.los_pairs),
               "los_pair_seconds": r.los, "nmac_events": r.nmac_events}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    hour = min(3600.0, spec.duration_s)
    start = max(0.0, spec.duration_s - hour)
    plot_traffic(r, airport, args.out / "tracks.png", start, spec.duration_s,
                 f"pattern pilots, up to {args.aircraft} aircraft, the last hour of {args.hours:g} h "
                 f"(seed {args.seed}); runway {r.runway}; blue arrivals, orange departures")
    print(f"{len(r.flights)} flights ({dict(ends)}), {r.go_arounds} go-arounds, "
          f"{len(r.los_pairs)} pairs lost separation (0.2 km), {r.nmac_events} NMAC -> {args.out}")
    return 0


def cmd_gen_data(args) -> int:
    from sitl.experiments.gendata import GenSetup, generate, plan_scenes
    if args.hours <= 0 or args.jobs < 1:
        raise UsageError("--hours must be > 0 and --jobs >= 1")
    _check_backend(args)
    if args.out.exists() and (not args.out.is_dir() or any(args.out.iterdir())):
        raise UsageError(f"--out {args.out}: not an empty folder; scenes are written only into a new or "
                         f"empty one (a dataset must hold what its manifest says; nothing was changed)")
    airport = load_airport(args.airport)
    setup = GenSetup(airport, PatternRules.load(args.pattern_rules), PilotConfig.load(args.pilots),
                     args.out)
    n = len(plan_scenes(args.hours, args.seed, airport))
    args.out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=n, desc="scenes", unit="scene", disable=None, file=sys.stderr) as bar:
        m = generate(setup, args.hours, args.seed, args.jobs, bar.update, args.backend, args.address)
    rows = sum(s["rows"] for s in m["scenes"])
    nmac = sum(s["nmac_events"] for s in m["scenes"])
    print(f"{len(m['scenes'])} scenes, {m['hours']} h, {rows} rows (aircraft-seconds), "
          f"splits {m['splits']}, {nmac} NMAC -> {args.out}")
    return 0


def cmd_compare(args) -> int:
    from sitl.experiments.compare import compare, table
    if not 100 <= args.resamples <= 1_000_000:
        raise UsageError(f"--resamples must be within 100..1000000, got {args.resamples}")
    result = compare(args.a, args.b, args.resamples, agents=args.agents)
    text = table(result)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        args.out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    print(text, end="")
    return 0


def cmd_table(args) -> int:
    from sitl.experiments.compare import load_run
    summaries, paired = [], []
    for p in args.summaries:
        f = p / "summary.json" if p.is_dir() else p
        try:
            summaries.append(json.loads(f.read_text()))
        except FileNotFoundError:
            raise UsageError(f"{f}: no such summary file") from None
        except json.JSONDecodeError as exc:
            raise UsageError(f"{f}: not valid JSON ({exc})") from None
        except UnicodeDecodeError:
            raise UsageError(f"{f}: not a text file (a JSON summary expected)") from None
        if not isinstance(summaries[-1], dict) or "planner" not in summaries[-1] or "agents" not in summaries[-1]:
            raise UsageError(f"{f}: not a self-play run summary (a JSON object with its planner and agents)")
        if (f.parent / "episodes.jsonl").exists() or (f.parent / ARCHIVE).exists():   # episodes to pair
            paired.append((summaries[-1], load_run(f.parent)[1]))
    attach_versus_sorts(paired)
    try:
        text = table_markdown(summaries)
    except KeyError as exc:
        raise UsageError(f"a summary has no {exc.args[0]!r}: written by another version of `sitl selfplay`? "
                         f"(flown again, or --resume'd, it is written anew)") from None
    if args.plot:
        from companion.plotting import picture_path
        from sitl.experiments.report import plot_rates
        plot = picture_path(args.plot, "rates.png")
        plot.parent.mkdir(parents=True, exist_ok=True)
        plot_rates(summaries, plot)
    if args.out:
        args.out.write_text(text)
    else:
        print(text, end="")
    return 0


def cmd_archive(args) -> int:
    for run in args.runs:
        dest = archive_run(run, args.into)
        size = sum(f.stat().st_size for f in dest.iterdir())
        print(f"{run} -> {dest} ({size / 1000:.0f} kB)")
    return 0


def cmd_run(args) -> int:
    from sitl.runner import run_scenario
    return run_scenario(args)


def cmd_relay(args) -> int:
    import signal
    import time
    from dataclasses import asdict
    from sitl.mavlink.relay import Impairment, UdpRelay
    imp = Impairment(args.loss, args.delay, args.jitter, args.duplicate, args.reorder, seed=args.seed)
    if args.outage_every is not None and not args.outage_every > args.outage_for:
        raise UsageError(f"--outage-every ({args.outage_every:g} s) must be longer than --outage-for "
                         f"({args.outage_for:g} s)")
    if args.listen == args.forward:
        raise UsageError(f"--listen and --forward are both port {args.listen}: the relay would send to itself")
    relay = UdpRelay(args.listen, args.forward)
    try:
        relay.start()
    except OSError as exc:
        raise UsageError(f"cannot listen on UDP port {args.listen}: {exc.strerror or exc}") from None
    relay.impair(imp)
    stop = {"now": False}
    previous = signal.signal(signal.SIGTERM, lambda *a: stop.update(now=True))
    print(f"relay: 127.0.0.1:{relay.listen_port} -> 127.0.0.1:{args.forward}; {imp}", flush=True)
    t0 = time.monotonic()
    next_cut = t0 + args.outage_every if args.outage_every else None
    try:
        while not stop["now"] and (args.duration is None or time.monotonic() - t0 < args.duration):
            if next_cut is not None and time.monotonic() >= next_cut:
                relay.cut(args.outage_for)
                next_cut += args.outage_every
            time.sleep(0.05)
    except KeyboardInterrupt:
        pass
    finally:
        relay.stop()
        signal.signal(signal.SIGTERM, previous)
    print(json.dumps(asdict(relay.stats)), flush=True)
    return 0


def cmd_link_sweep(args) -> int:
    from companion.airport import DEFAULT_PATTERN_RULES
    from companion.sorts import DEFAULT_SORTS_PARAMS
    from companion.app.costmap_cache import cached_map
    from sitl.experiments.link_sweep import CASES, sweep, table
    from sitl.scenario import load_scenario
    if not 1 <= args.flights <= 1000:
        raise UsageError(f"--flights must be within 1..1000, got {args.flights}")
    if not 0 < args.speedup <= 100:
        raise UsageError(f"--speedup must be within (0, 100], got {args.speedup:g}")
    cases = CASES
    if args.cases:
        names = [n.strip() for n in args.cases.split(",")]
        unknown = [n for n in names if n not in {c.name for c in CASES}]
        if unknown:
            raise UsageError(f"--cases: unknown {unknown}; the impairments are: "
                             + "; ".join(c.name for c in CASES))
        cases = tuple(c for c in CASES if c.name in names)
    scenario = load_scenario(args.scenario)            # a bad file refused before any flight
    costmap = cached_map(scenario.airport.source, DEFAULT_PATTERN_RULES, DEFAULT_SORTS_PARAMS).resolve()
    out = args.out.resolve()
    flights = sweep(cases, args.scenario.resolve(), list(range(args.seed, args.seed + args.flights)),
                    args.speedup, out, costmap, args.max_wall)
    out.mkdir(parents=True, exist_ok=True)
    (out / "flights.jsonl").write_text("".join(json.dumps(f) + "\n" for f in flights))
    text = table(flights, args.speedup)
    (out / "table.md").write_text(text)
    print(text, end="")
    return 0


def cmd_landings(args) -> int:
    from sitl.experiments.landings import DEFAULT_WINDS, fly_landing
    if not 0.5 <= args.final_nm <= 10:
        raise UsageError(f"--final-nm must be within 0.5..10, got {args.final_nm}")
    airport, params = load_airport(args.airport), AircraftParams.load(args.aircraft_params)
    airport.runway(args.runway)                     # a KeyError naming the runways if unknown
    if args.seeds > 1 and args.turbulence == "none":
        raise UsageError("--seeds N draws N turbulence seeds: give --turbulence light, moderate or severe")
    rows = []
    for seed in range(1, args.seeds + 1):
        for rel, kt in DEFAULT_WINDS:
            r = fly_landing(airport, params, args.runway, args.final_nm, rel, kt, args.turbulence, seed)
            if args.seeds > 1:
                r = {"seed": seed, **r}
            print(json.dumps(r), flush=True)
            rows.append(r)
    ok = [r for r in rows if r["outcome"] == "stopped"]
    print(f"landings: {len(ok)} of {len(rows)} stopped on the runway", file=sys.stderr)
    for reason, n in Counter(r["crash"].split(":")[0] for r in rows if r["crash"]).most_common():
        print(f"  {n} x {reason}", file=sys.stderr)
    return 0 if len(ok) == len(rows) else 1


def cmd_primitive_fidelity(args) -> int:
    import numpy as np
    from sitl.experiments.fidelity import cases, rescore, summarise
    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    from companion.aircraft import Performance
    airport, aircraft = load_airport(args.airport), AircraftParams.load(args.aircraft_params)
    params = load_planner_params(args.params)
    performance = Performance.load(args.aircraft_params, args.response)
    ideal = params.primitives
    prims = ideal if args.ideal else ideal.for_aircraft(performance)
    if args.actions and not all(0 <= a < ideal.size for a in args.actions):
        raise UsageError(f"--actions: primitive indices are 0..{ideal.size - 1}")
    work = cases(ideal, aircraft.limits.airspeed_cruise, args.actions)
    wall0 = time.monotonic()
    if args.runs_from:
        results = rescore(_read_runs(args.runs_from), prims)
    else:
        results = _fly_primitives(args, airport, aircraft, params, prims, work,
                                  _firmware(args.autopilot, aircraft))
    summary = summarise(results, prims)
    summary["wall_s"], summary["jobs"] = round(time.monotonic() - wall0, 1), args.jobs
    summary["predicted_with"] = ("ideal primitives" if args.ideal
                                 else f"{args.aircraft_params} [performance] response {args.response}")
    # who flew them: this run's --autopilot, or the recorded flights' own
    summary["autopilot"] = (",".join(sorted({r.get("autopilot", "sitl") for r in results})) if args.runs_from
                            else args.autopilot)
    summary["flights_from"] = str(args.runs_from) if args.runs_from else None
    summary["not_in_the_envelope"] = [prims.describe(int(a)) for a in np.flatnonzero(~prims.flyable)]
    if args.fit:
        from sitl.experiments.fidelity import fit_response
        summary["response_fit"] = fit_response(results, ideal, performance)
        fitted = replace(prims, response=replace(performance.response, **summary["response_fit"]["fit"]))
        summary["with_the_fit"] = summarise(rescore(results, fitted), fitted)["overall"]
        print(f"response fit: {summary['response_fit']}")
        print(f"with the fit: end error median {summary['with_the_fit']['all']['end_error_m_median']} m, "
              f"steady {summary['with_the_fit']['steady']['end_error_m_median']} m")
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "runs.jsonl").open("w") as fh:
        for r in results:
            fh.write(json.dumps(r) + "\n")
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    _print_fidelity(summary, len(results), args.out)
    return 0


def _read_runs(path: Path) -> list[dict]:
    """The flights of an earlier `sitl primitive-fidelity` (its runs.jsonl)."""
    try:
        lines = [line for line in path.read_text().splitlines() if line.strip()]
    except OSError as exc:
        raise UsageError(f"--from {path}: {exc.strerror}") from None
    runs = []
    for n, line in enumerate(lines, 1):
        try:
            r = json.loads(line)
            r["flown"], r["start"], r["wind_en"], r["action"]
        except KeyError as exc:
            raise UsageError(f"--from {path}: line {n} is not a flight of sitl primitive-fidelity "
                             f"(no {exc.args[0]!r})") from None
        except (ValueError, TypeError) as exc:
            raise UsageError(f"--from {path}: line {n} is not a flight of sitl primitive-fidelity ({exc})") from None
        runs.append(r)
    if not runs:
        raise UsageError(f"--from {path}: no flights in it")
    return runs


def _fly_primitives(args, airport, aircraft, params, prims, work, binary: Path | None) -> list[dict]:
    """The cases flown by the SITL's guided autopilot, or by the firmware `binary`."""
    from sitl.experiments.fidelity import sweep
    with tqdm(total=len(work), desc="primitives", unit="run", disable=None, file=sys.stderr) as bar:
        if binary is not None:
            from sitl.experiments.firmware_fidelity import sweep as firmware_sweep
            args.out.mkdir(parents=True, exist_ok=True)
            return firmware_sweep(airport, aircraft, prims, params.executor_lead, work, binary,
                                  args.jobs, args.out, bar.update)
        return sweep(airport, aircraft, prims, params.executor_lead, work, args.jobs, bar.update)


def _firmware(text: str, aircraft: AircraftParams) -> Path | None:
    """An `--autopilot` of the sitl commands: None for the SITL's own, the
    firmware's binary for arduplane[:PATH] (found and executable, and the
    aircraft file holding the firmware's [arduplane] section)."""
    from sitl.scenario import parse_autopilot
    autopilot, binary = parse_autopilot(text, lambda why: UsageError(f"--autopilot: {why}"))
    if autopilot != "arduplane":
        return None
    if aircraft.arduplane is None:
        raise UsageError(f"--autopilot {text}: {aircraft.source} has no [arduplane] section "
                         "(the firmware's parameter files)")
    from sitl.arduplane.firmware import find_binary
    return find_binary(binary)


def cmd_autotune(args) -> int:
    from sitl.arduplane.autotune import autotune, parm_lines
    from sitl.scenario import parse_autopilot
    if parse_autopilot(args.autopilot, lambda why: UsageError(f"--autopilot: {why}"))[0] != "arduplane":
        raise UsageError(f"--autopilot: AUTOTUNE is the ArduPlane firmware's, got {args.autopilot!r}")
    if not 1 <= args.level <= 10:
        raise UsageError(f"--level must be within 1..10, got {args.level}")
    if args.roll_s < 40 or args.pitch_s < 20:
        raise UsageError("--roll-s must be >= 40 and --pitch-s >= 20 (ten reversals each, at the least)")
    if not 0.2 <= args.throttle <= 1.0:
        raise UsageError(f"--throttle must be within 0.2..1, got {args.throttle:g}")
    aircraft = AircraftParams.load(args.aircraft_params)
    gains = autotune(aircraft, load_airport(args.airport), _firmware(args.autopilot, aircraft), args.out, args.level,
                     args.roll_s, args.pitch_s, args.throttle)
    print(f"# AUTOTUNE level {args.level}: {args.roll_s:g} s of roll and {args.pitch_s:g} s of pitch reversals")
    print(parm_lines(gains), end="")
    return 0


def _print_fidelity(summary: dict, runs: int, out: Path) -> None:
    o = summary["overall"]
    print(f"{runs} runs: end error median {o['all']['end_error_m_median']} m "
          f"(p90 {o['all']['end_error_m_p90']} m), track error median {o['all']['track_error_m_median']} m; "
          f"steady air from its own speed: end error median {o['steady']['end_error_m_median']} m; "
          f"{len(summary['cannot_fly'])} primitives it cannot fly -> {out}")
    if summary.get("unsettled_runs"):
        print(f"{summary['unsettled_runs']} runs left out: their settle leg never reached steady flight")
    print("| family | steady: end error median / p90 (m) | all: end / track median (m) |")
    print("|---|---|---|")
    for name, f in summary["families"].items():
        print(f"| {name} | {f['steady']['end_error_m_median']} / {f['steady']['end_error_m_p90']} | "
              f"{f['all']['end_error_m_median']} / {f['all']['track_error_m_median']} |")
    for u in summary["cannot_fly"]:
        p = u["primitive"]
        print(f"cannot fly: {p['airspeed_kt']:.0f} kt, bank {p['bank_deg']:+.0f}, {p['climb_rate_fpm']:+.0f} ft/min: {u['why']}")


def cmd_bench(args) -> int:
    from sitl.experiments.bench import bench
    print(json.dumps(bench(args.aircraft, args.sim_seconds), indent=2))
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    commands = {"selfplay": cmd_selfplay, "table": cmd_table, "archive": cmd_archive, "traffic": cmd_traffic,
                "gen-data": cmd_gen_data, "run": cmd_run, "bench": cmd_bench,
                "landings": cmd_landings, "relay": cmd_relay, "link-sweep": cmd_link_sweep, "compare": cmd_compare, "primitive-fidelity": cmd_primitive_fidelity,
                "autotune": cmd_autotune}
    return run_main("sitl", lambda: commands[args.command](args), args.verbose)


if __name__ == "__main__":
    sys.exit(main())
