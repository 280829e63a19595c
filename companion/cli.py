"""The `companion` command."""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .airspace.airport import DEFAULT_AIRPORT, DEFAULT_PATTERN_RULES, PatternRules, load_airport
from .app.config import DEFAULT_COMPANION
from .app.cli_util import positive_float, run_main, setup_logging
from .errors import UsageError
from .sorts import DEFAULT_SORTS_PARAMS, load_planner_params


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="companion", description="SoRTS autonomy companion")
    ap.add_argument("-v", "--verbose", action="store_true")
    sub = ap.add_subparsers(dest="command", required=True)

    def common(p):
        p.add_argument("--airport", type=Path, default=DEFAULT_AIRPORT)
        p.add_argument("--pattern-rules", type=Path, default=DEFAULT_PATTERN_RULES)
        p.add_argument("--params", type=Path, default=DEFAULT_SORTS_PARAMS, help="planner parameters")

    b = sub.add_parser("bench", help="planner decision latency (p50/p99), JSON to stdout")
    common(b)
    b.add_argument("--planner", default="sorts", choices=("sorts", "ablation"))
    b.add_argument("--decisions", type=int, default=300, help="decisions timed per case")
    b.add_argument("--agents", default="2,5", help="comma-separated agent counts")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--costmap", type=Path)

    t = sub.add_parser("train-social", help="train the social model on TrajAir-format data")
    common(t)
    t.add_argument("--data", type=Path, required=True, action="append",
                   help="folder with train/ (val/, test/) TrajAir files; repeat it for several airports "
                        "(each folder's own, from its manifest; --airport for one without)")
    t.add_argument("--out", type=Path, required=True, help="weights file to write (.npz)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--epochs", type=int, default=40)

    e = sub.add_parser("eval-social", help="ADE/FDE and primitive accuracy on the test split, vs constant velocity")
    common(e)
    e.add_argument("--data", type=Path, required=True)
    e.add_argument("--weights", type=Path, required=True)
    e.add_argument("--split", default="test", choices=("train", "val", "test", "all"),
                   help="the scenes scored (all: every split, for an airport held out of training)")
    e.add_argument("--out", type=Path, help="also write the report here (JSON)")

    r = sub.add_parser("run", help="fly with an autopilot over MAVLink")
    r.add_argument("--connect", required=True, metavar="URL",
                   help="udpin:0.0.0.0:14550, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyAMA0,921600")
    r.add_argument("--config", type=Path, default=DEFAULT_COMPANION, help="companion settings (TOML)")
    r.add_argument("--log-dir", type=Path, help="this flight's log folder (default: [log] dir/TIME)")
    r.add_argument("--exit-when-landed", action="store_true", help="stop once stopped on the runway")
    r.add_argument("--max-wall", type=float, metavar="S", help="stop after this many seconds of wall time")
    r.add_argument("--params", type=Path, help="planner parameters (default: the config's)")
    r.add_argument("--costmap", type=Path, help="a saved cost map (default: the config's, or built)")
    r.add_argument("--planner", choices=("sorts", "ablation"), help="the planner (default: the config's)")
    r.add_argument("--airport", type=Path, metavar="FILE", help="the airport file (default: the config's)")
    r.add_argument("--response", metavar="NAME",
                   help="how the aircraft takes up targets, as the aircraft file measured it for its autopilot: "
                        "default ([performance]) or the name of a [performance.NAME] table, e.g. arduplane "
                        "(default: the config's [aircraft] response)")

    ck = sub.add_parser("check", help="pre-flight check of the link, the vehicle, ADS-B and the parameters")
    ck.add_argument("--connect", required=True, metavar="URL", help="as for run")
    ck.add_argument("--config", type=Path, default=DEFAULT_COMPANION, help="companion settings (TOML)")
    ck.add_argument("--listen", type=float, default=10.0, metavar="S",
                    help="wall seconds to listen at most (default 10)")

    sv = sub.add_parser("install-service", help="write a systemd unit that runs `companion run` on this computer")
    sv.add_argument("--connect", required=True, metavar="URL", help="as for run")
    sv.add_argument("--config", type=Path, default=DEFAULT_COMPANION, help="companion settings (TOML)")
    sv.add_argument("--unit-dir", type=Path, default=Path("/etc/systemd/system"),
                    help="where the unit file goes (default /etc/systemd/system)")
    sv.add_argument("--user", help="the user it runs as (default: you)")
    sv.add_argument("--name", default="sorts-companion", help="the unit's name (default sorts-companion)")

    kg = sub.add_parser("keygen", help="write a MAVLink 2 signing key file (mode 600)")
    kg.add_argument("file", type=Path)
    kg.add_argument("--passphrase", help="derive it as MAVProxy's `signing setup PASSPHRASE` does (default: random)")

    pl = sub.add_parser("plot", help="a flight's picture from its log folder (PNG)")
    pl.add_argument("log_dir", type=Path)
    pl.add_argument("--out", type=Path, help="the PNG to write (default LOG_DIR/flight.png)")
    rp = sub.add_parser("replay", help="re-plan a flight's recorded decisions offline; how many match")
    rp.add_argument("log_dir", type=Path)
    rp.add_argument("--limit", type=int, help="replay at most this many decisions")
    dm = sub.add_parser("demo", help="the SITL and a companion over loopback MAVLink, flown to a landing")
    dm.add_argument("--out", type=Path, default=Path("runs/demo"))
    dm.add_argument("--scenario", type=Path, help="a SITL scenario (default: the SITL's default)")
    dm.add_argument("--airport", type=Path, metavar="FILE",
                    help="fly the scenario at this airport (params/airports/*.toml; default: the scenario's own)")
    dm.add_argument("--timeout", type=positive_float, help="wall seconds before giving up (default 600, or the "
                                                   "scenario's length at --speedup)")
    dm.add_argument("--crowd", type=int, metavar="N", help="N more aircraft holding around the field, "
                                                          "heard as ADS-B (a crowded sky)")
    dm.add_argument("--pilots", type=Path, metavar="FILE",
                    help="the traffic's pattern-pilot styles (default the SITL's params/pilots.toml), "
                         "e.g. a field's local habit")
    dm.add_argument("--seed", type=int, help="the scenario's seed instead of its own (the pilots' styles, "
                                             "turbulence, ADS-B noise)")
    dm.add_argument("--speedup", type=float, metavar="X",
                    help="pace the SITL at X times real time (1: real time), in lockstep; default as fast "
                         "as the companion answers")
    dm.add_argument("--autopilot", metavar="NAME", default="sitl",
                    help="who flies the ownship: sitl (the SITL's guided autopilot, the default) or "
                         "arduplane[:PATH] (ArduPilot's ArduPlane SITL firmware; PATH defaults to $ARDUPLANE_SITL)")

    apt = sub.add_parser("airport", help="airport files: import one from OurAirports' public data")
    apt_sub = apt.add_subparsers(dest="airport_command", required=True)
    imp = apt_sub.add_parser("import", help="write params/airports/IDENT.toml from OurAirports' runways.csv "
                                            "(and airports.csv)")
    imp.add_argument("ident", help="the airport's ident in the data, e.g. KPAO")
    imp.add_argument("--runways", type=Path, required=True, help="OurAirports' runways.csv")
    imp.add_argument("--airports", type=Path, help="OurAirports' airports.csv: the name, elevation and "
                                                   "reference point (default: the runways' highest end)")
    imp.add_argument("--right", nargs="+", default=[], metavar="RWY",
                     help="runway ends with right traffic (default: left everywhere)")
    imp.add_argument("--pattern-altitude-ft-agl", type=positive_float, default=1000.0, metavar="FT",
                     help="traffic pattern altitude above the field (default 1000)")
    imp.add_argument("--name", help="the airport's name (default: airports.csv's, else the ident)")
    imp.add_argument("--elevation-ft", type=float, metavar="FT",
                     help="the field elevation, where the data has none (or to override it)")
    imp.add_argument("--calm-wind", metavar="RWY",
                     help="the runway used in calm wind (default: the longest strip's low-numbered end)")
    imp.add_argument("--skip", nargs="+", default=[], metavar="STRIP",
                     help="strips to leave out, e.g. 18/36 (a row the data cannot make a runway of)")
    imp.add_argument("--out", type=Path, help="the file to write (default params/airports/IDENT.toml)")
    imp.add_argument("--force", action="store_true", help="replace the file if it exists")

    ln = sub.add_parser("learn", help="a field's traffic from the companion's own flight logs: the social model "
                                      "fine-tuned and the cost map rebuilt, written only if better on held-out flights")
    ln.add_argument("log_dirs", type=Path, nargs="+", metavar="LOGDIR", help="flight log folders (companion run's)")
    ln.add_argument("--airport", type=Path, required=True, help="the airport file of the field")
    ln.add_argument("--out", type=Path, required=True, help="a new folder: data/, report.json, and if better "
                                                            "social.npz, social.md, costmap.npz, sorts.toml")
    ln.add_argument("--params", type=Path, default=DEFAULT_SORTS_PARAMS, help="planner parameters (the model in use)")
    ln.add_argument("--pattern-rules", type=Path, default=DEFAULT_PATTERN_RULES)
    ln.add_argument("--epochs", type=int, default=12)
    ln.add_argument("--seed", type=int, default=0)

    c = sub.add_parser("costmap", help="build the cost map and save it to a file")
    common(c)
    c.add_argument("--trajair", type=Path, action="append", default=[],
                   help="a folder of TrajAir .txt files to add (repeatable)")
    c.add_argument("--out", type=Path, required=True)
    return ap


def _load(args):
    from .sorts import CostMap
    airport = load_airport(args.airport)
    rules = PatternRules.load(args.pattern_rules)
    params = load_planner_params(args.params)
    costmap = None
    if getattr(args, "costmap", None):
        costmap = CostMap.load(args.costmap, airport, params.costmap)
    return airport, rules, params, costmap


def cmd_bench(args) -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from .app.bench import bench_report, closed_loop_latency
    from .app.costmap_cache import cached_costmap
    try:
        counts = [int(x) for x in args.agents.split(",")]
    except ValueError:
        raise UsageError(f"--agents: expected comma-separated integers, got {args.agents!r}") from None
    if args.decisions < 1 or any(n < 1 for n in counts):
        raise UsageError("--decisions and --agents must be >= 1")
    airport, rules, params, costmap = _load(args)
    costmap = costmap or cached_costmap(airport, rules, params.costmap)
    cases = {f"{n}_agents": closed_loop_latency(airport, rules, params, costmap, args.planner, n,
                                                args.decisions, args.seed) for n in counts}
    report = bench_report(cases, params)
    report["planner"] = args.planner
    print(json.dumps(report, indent=2))
    return 0


def cmd_costmap(args) -> int:
    from .sorts import CostMap
    airport, rules, params, _ = _load(args)
    cm = CostMap.build(airport, rules, params.costmap, args.trajair)
    cm.save(args.out)
    print(f"cost map for {airport.icao}: grid {cm.grid.shape}, "
          f"{100 * float((cm.grid > 0).mean()):.2f}% of cells visited; sources: "
          f"{'; '.join(cm.meta['sources'])} -> {args.out}")
    return 0


def cmd_train_social(args) -> int:
    from tqdm import tqdm

    from .social_training.train import TrainConfig, data_airport, split_folders, train_and_save
    from .trajair import trajair_files
    airport, rules, params, _ = _load(args)
    if args.epochs < 1:
        raise UsageError(f"--epochs must be >= 1, got {args.epochs}")
    if args.out.is_dir():
        raise UsageError(f"--out {args.out}: is a folder, expected a weights file (.npz)")
    if args.out.suffix != ".npz":
        raise UsageError(f"--out {args.out}: weights are written as .npz (numpy's format, read without torch); "
                         f"name the file NAME.npz")
    if args.out.exists():
        raise UsageError(f"--out {args.out}: exists; not overwritten (give another file, or remove it)")
    datasets = [(d, data_airport(d, airport)) for d in args.data]
    n_files = 0
    for d in args.data:
        folders = split_folders(d)
        n_files += sum(len(trajair_files(folders[s])) for s in ("train", "val") if s in folders)
    with tqdm(total=n_files, desc="samples", unit="file", disable=None, file=sys.stderr) as bar:
        ep = tqdm(total=args.epochs, desc="epochs", unit="epoch", disable=None, file=sys.stderr)
        report = train_and_save(datasets, args.out, params.primitives, params.social_cv,
                                TrainConfig(seed=args.seed, epochs=args.epochs),
                                lambda: bar.update(), lambda h: (ep.update(), ep.set_postfix(h)))
        ep.close()
    last = report["epochs"][-1]
    print(f"trained on {report['train_samples']} samples ({report['val_samples']} val) in "
          f"{report['train_s']} s, {len(report['epochs'])} epochs, best val NLL {report['best_val_nll']} "
          f"(last epoch train {last['train_nll']}) -> {args.out}")
    return 0


def cmd_eval_social(args) -> int:
    from .sorts import load_weights
    from .social_training.train import data_airport, evaluate, load_split_samples
    airport, rules, params, _ = _load(args)
    airport = data_airport(args.data, airport)
    net, _, layout = load_weights(args.weights, params.primitives, airport)
    splits = [s for s in ("train", "val", "test") if args.split in (s, "all") and (args.data / s).is_dir()]
    if not splits:
        raise UsageError(f"--data {args.data}: no {args.split}/ folder of TrajAir files")
    from .social_training.data import Samples
    got = load_split_samples(args.data, airport, layout, params.primitives, tuple(splits))
    samples = Samples.concat([got[s] for s in splits])
    report = evaluate(net, layout, airport, params.primitives, params.social_cv, samples)
    report.update({"weights": str(args.weights), "data": str(args.data), "airport": airport.icao,
                   "split": args.split})
    text = json.dumps(report, indent=2)
    if args.out:
        args.out.write_text(text + "\n")
    print(text)
    return 0


def cmd_run(args) -> int:
    from .app.config import CompanionConfig
    from .app.run import run
    if args.max_wall is not None and not args.max_wall > 0:
        raise UsageError(f"--max-wall must be > 0, got {args.max_wall}")
    cfg = CompanionConfig.load(args.config)
    if args.airport:
        cfg = cfg.at_airport(args.airport)
    if args.planner:
        from dataclasses import replace
        cfg = replace(cfg, planner=args.planner)
    if args.response:
        from dataclasses import replace
        from .aircraft import Performance
        from .config import ConfigError
        try:
            Performance.load(cfg.aircraft, args.response)
        except ConfigError as exc:
            raise ConfigError(f"--response {args.response}: {exc}") from None
        cfg = replace(cfg, response=args.response)
    return run(args.connect, cfg, args.log_dir, args.exit_when_landed, args.max_wall, args.params, args.costmap)


def cmd_check(args) -> int:
    from .app.check import check
    from .app.config import CompanionConfig
    if not 1.0 <= args.listen <= 600:
        raise UsageError(f"--listen must be within 1..600 s, got {args.listen}")
    code, report = check(args.connect, CompanionConfig.load(args.config), args.listen)
    print(report)
    return code


def cmd_install_service(args) -> int:
    from .app.config import CompanionConfig
    from .app.service import install
    from .link.mavlink import validate_url
    validate_url(args.connect)
    CompanionConfig.load(args.config)                 # a broken config fails now, not at boot
    path = install(args.connect, args.config, args.unit_dir, args.user, args.name)
    print(f"wrote {path}\nthen: sudo systemctl daemon-reload && sudo systemctl enable --now {args.name}"
          f"\nits log: journalctl -u {args.name} -f")
    return 0


def cmd_keygen(args) -> int:
    from .link.signing import new_key, write_key
    write_key(args.file, new_key(args.passphrase))
    print(f"wrote {args.file} (mode 600); give the same key to the autopilot "
          f"({'MAVProxy: signing setup PASSPHRASE' if args.passphrase else 'as 64 hex digits'})")
    return 0


def cmd_plot(args) -> int:
    from .app.plot import plot_flight
    print(plot_flight(args.log_dir, args.out))
    return 0


def cmd_replay(args) -> int:
    from .app.replay import replay
    if args.limit is not None and args.limit < 1:
        raise UsageError(f"--limit must be >= 1, got {args.limit}")
    report = replay(args.log_dir, args.limit)
    print(json.dumps(report, indent=2))
    return 0


def cmd_airport(args) -> int:
    from .app.airport_import import import_command
    print(import_command(args))
    return 0


def cmd_learn(args) -> int:
    from .app.learn import learn
    if args.epochs < 1:
        raise UsageError(f"--epochs must be >= 1, got {args.epochs}")
    r = learn(args.log_dirs, args.airport, args.out, args.params, args.pattern_rules, args.epochs, args.seed)
    h = r["held_out"]
    print(f"{r['flights']} flights at {r['airport']}: {r['train_samples']} training samples, {r['test_samples']} "
          f"held out. ADE at 20 s on the held-out flights: fine-tuned {h['learned']['ade_20s_km']} km, in use "
          f"{h['in_use']['ade_20s_km']} km, constant velocity {h['constant_velocity']['ade_20s_km']} km; "
          + (f"written: {', '.join(r['written'])}" if r["better"] else "not better: nothing written but the report")
          + f" ({args.out / 'report.json'})")
    return 0


def cmd_demo(args) -> int:
    from .app.demo import demo
    return demo(args.out, args.scenario, args.timeout, crowd=args.crowd, speedup=args.speedup,
                autopilot=args.autopilot, airport=args.airport, pilots=args.pilots, seed=args.seed)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.verbose)
    commands = {"bench": cmd_bench, "costmap": cmd_costmap, "train-social": cmd_train_social,
                "eval-social": cmd_eval_social, "run": cmd_run, "check": cmd_check, "install-service": cmd_install_service, "keygen": cmd_keygen, "plot": cmd_plot, "replay": cmd_replay,
                "demo": cmd_demo, "airport": cmd_airport, "learn": cmd_learn}
    return run_main("companion", lambda: commands[args.command](args), args.verbose)


if __name__ == "__main__":
    sys.exit(main())
