"""`sitl selfplay`: the paper's self-play experiment, one run per planner and agent count."""
from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass, replace
from pathlib import Path


from companion.airspace.airport import DEFAULT_AIRPORT, DEFAULT_PATTERN_RULES, PatternRules, load_airport
from companion.app.cli_util import nonnegative_int
from companion.errors import UsageError
from companion.sorts import DEFAULT_SORTS_PARAMS, CostMap, load_planner_params, make_social
from sitl.commands.args import SOCIAL, agent_counts, backend_args, check_backend, firmware_binary, mix, planner_list
from sitl.experiments.config import DEFAULT_SELFPLAY, SelfPlayConfig
from sitl.experiments.config import PILOTS
from sitl.traffic.avoidance import DEFAULT_AVOIDANCE, AvoidanceParams
from sitl.traffic.pilots import DEFAULT_PILOTS, PilotConfig
from sitl.vehicle.aircraft_params import DEFAULT_AIRCRAFT, AircraftParams



def add_parsers(sub) -> None:
    sp = sub.add_parser("selfplay", help="the paper's self-play experiment")
    sp.add_argument("--planner", type=planner_list,
                    help="sorts | ablation | daa (reference following with DO-365 DAA bands) | "
                         "pattern (rule-based pilots: the 'Human' row) | pattern-avoid (the pilots with "
                         "ArduPlane's ADS-B avoidance), or several comma-separated (default sorts)")
    sp.add_argument("--agents", type=agent_counts, help="agents per episode: 2, 2-5 or 2,4 (default 2)")
    sp.add_argument("--mix", type=mix, metavar="PLANNER:N,...",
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
    backend_args(sp, "episodes")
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
    sp.set_defaults(run=cmd_selfplay)


def cmd_selfplay(args) -> int:
    from companion.aircraft import ApproachProfile, Performance
    from companion.airspace.arrivals import ring_capacity
    from companion.app.costmap_cache import cached_costmap
    from sitl.experiments.compare import attach_versus_sorts
    from sitl.experiments.report import PLANNER_LABELS, pick_episodes_to_plot, plot_episode, table_markdown
    from sitl.experiments.run_folder import RunFolder
    from sitl.experiments.selfplay import Setup, iter_table, now
    from tqdm import tqdm
    if args.mix and (args.planner or args.agents):
        raise UsageError("--mix names the planners and the agent count: give it without --planner and --agents")
    if args.mix and args.world == "mavlink":
        raise UsageError("--mix flies in the kinematic and jsbsim worlds, not --world mavlink")
    if args.turbulence != "none" and args.world == "kinematic":
        raise UsageError("--turbulence needs flight dynamics: add --world jsbsim")
    check_backend(args)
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
    binary = firmware_binary(args.autopilot, AircraftParams.load(args.aircraft_params))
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
        cached_costmap(airport, rules, params.costmap)
    runs = [(p, n) for n in args.agents for p in args.planner]
    single = len(runs) == 1
    if any(p in SOCIAL for p in (args.mix or args.planner)):
        make_social(params, airport)          # fail now, with a clear message, if weights are missing
    cases = []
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
                      else params.for_aircraft(Performance.load(args.aircraft_params).at_altitude(
                                               airport.pattern_altitude), ApproachProfile.load(args.aircraft_params)))
        setup = Setup(airport=airport, rules=rules, params=run_params, config=config, costmap=costmap,
                      planner="mix" if args.mix else planner, pilots=pilots, world=args.world,
                      aircraft=AircraftParams.load(args.aircraft_params) if args.world != "kinematic" else None,
                      companions=args.companions, work_dir=out.resolve(), costmap_file=costmap_file,
                      params_file=args.params.resolve(), mix=args.mix, turbulence=args.turbulence, avoidance=AvoidanceParams.load(args.avoidance),
                      autopilot=autopilot, autopilot_path=binary)
        folder = RunFolder(out, _manifest(args, setup, planner, agents, params))
        done = folder.start(args.resume, args.episodes)
        cases.append(_Run(planner, agents, setup, folder, out, done,
                          [e for e in range(args.episodes) if e not in done]))
    summaries, episodes, outs = [], [], []

    def finish(run: _Run, elapsed_s: float) -> None:
        results = [run.done[e] for e in sorted(run.done)]
        run.folder.close(results)
        summary = _run_summary(results, run.setup, run.agents, args, params, run.folder.elapsed_before_s + elapsed_s)
        summaries.append(summary)
        episodes.append({ep["episode"]: ep for ep in results})
        outs.append(run.out)
        (run.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        (run.out / "table.md").write_text(table_markdown([summary]))
        title = f"mixed traffic {run.setup.label}" if args.mix else PLANNER_LABELS.get(run.planner, run.planner)
        for ep in pick_episodes_to_plot(results, args.plots):
            plot_episode(ep, airport, run.out / f"episode_{ep['episode']:03d}.png",
                         f"{title}, {run.agents} agents, episode {ep['episode']} (seed {args.seed})")
        for row in summary.get("by_planner", {}).values() or [summary]:
            who = f"{row['planner']} in {run.setup.label}" if args.mix else run.planner
            print(f"{who} x{run.agents}: success {100 * row['success']:.1f}%  "
                  f"LoS {100 * row['los']:.1f}%  timeout {100 * row['timeout']:.1f}%  "
                  f"offtrack {100 * row['offtrack']:.1f}%  NMAC {100 * row['nmac']:.1f}%  "
                  f"decision p50 {row['decision_ms_p50']} ms p99 {row['decision_ms_p99']} ms"
                  f"  -> {run.out}")
        los_pairs = summary["pairs"].get(config.los.name)
        if args.mix and los_pairs:
            print(f"  pairs that lost separation: {los_pairs['by_pair']}; had to give way: "
                  f"{los_pairs['gives_way']}")

    t0 = now()
    total = len(cases) * args.episodes
    with tqdm(total=total, initial=total - sum(len(c.todo) for c in cases), desc="episodes", unit="ep",
              disable=None, file=sys.stderr) as bar:
        for run in cases:                    # resumed with nothing left to fly
            if not run.todo:
                finish(run, 0.0)
        for k, ep in iter_table([(c.setup, c.agents, c.todo) for c in cases], args.seed, args.jobs,
                                bar.update, args.backend, args.address):
            run = cases[k]
            run.done[ep["episode"]] = ep
            run.folder.add(ep, now() - t0)
            if len(run.done) == args.episodes:
                finish(run, now() - t0)
    # the table in the order the runs were asked for, whichever finished first
    order = sorted(range(len(outs)), key=lambda i: [c.out for c in cases].index(outs[i]))
    summaries, episodes, outs = ([x[i] for i in order] for x in (summaries, episodes, outs))
    if not single:
        # each planner's difference from SoRTS on the same episodes, in its summary and the table
        attach_versus_sorts(list(zip(summaries, episodes, strict=True)))
        for out, summary in zip(outs, summaries, strict=True):
            if "versus_sorts" in summary:
                (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        (args.out / "table.md").write_text(table_markdown(summaries))
        print(f"table: {args.out / 'table.md'}")
    return 0


@dataclass
class _Run:
    """One planner at one agent count: its setup, its folder, its episodes."""
    planner: str
    agents: int
    setup: object
    folder: object
    out: Path
    done: dict
    todo: list


def _manifest(args, setup, planner: str, agents: int, params) -> dict:
    """What a run's episodes depend on: a resumed run must match it."""
    from sitl.experiments.run_folder import code_digest, file_digest, runtime_versions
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
    from sitl.experiments.selfplay import pair_summary, summarise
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
