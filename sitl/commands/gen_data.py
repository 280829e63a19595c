"""`sitl gen-data`: synthetic TrajAir-format traffic for training the social model."""
from __future__ import annotations

import os
import sys
from pathlib import Path


from companion.airspace.airport import DEFAULT_AIRPORT, DEFAULT_PATTERN_RULES, PatternRules, load_airport
from companion.app.cli_util import positive_float
from companion.errors import UsageError
from sitl.commands.args import backend_args, check_backend
from sitl.traffic.pilots import DEFAULT_PILOTS, PilotConfig



def add_parsers(sub) -> None:
    gd = sub.add_parser("gen-data", help="synthetic TrajAir-format traffic flown by pattern pilots")
    gd.add_argument("--hours", type=positive_float, required=True, help="hours of scenes to generate")
    gd.add_argument("--seed", type=int, default=0)
    gd.add_argument("--out", type=Path, required=True)
    gd.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    backend_args(gd, "scenes")
    gd.add_argument("--airport", type=Path, default=DEFAULT_AIRPORT)
    gd.add_argument("--pattern-rules", type=Path, default=DEFAULT_PATTERN_RULES)
    gd.add_argument("--pilots", type=Path, default=DEFAULT_PILOTS)
    gd.set_defaults(run=cmd_gen_data)


def cmd_gen_data(args) -> int:
    from tqdm import tqdm
    from sitl.experiments.gendata import GenSetup, generate, plan_scenes
    if args.hours <= 0 or args.jobs < 1:
        raise UsageError("--hours must be > 0 and --jobs >= 1")
    check_backend(args)
    if args.out.exists() and (not args.out.is_dir() or any(args.out.iterdir())):
        raise UsageError(f"--out {args.out}: not an empty folder; scenes are written only into a new or "
                         f"empty one (a dataset must hold what its manifest says; nothing was changed)")
    airport = load_airport(args.airport)
    setup = GenSetup(airport=airport, rules=PatternRules.load(args.pattern_rules), pilots=PilotConfig.load(args.pilots),
                     out=args.out)
    n = len(plan_scenes(args.hours, args.seed, airport))
    args.out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=n, desc="scenes", unit="scene", disable=None, file=sys.stderr) as bar:
        m = generate(setup, args.hours, args.seed, args.jobs, bar.update, args.backend, args.address)
    rows = sum(s["rows"] for s in m["scenes"])
    nmac = sum(s["nmac_events"] for s in m["scenes"])
    print(f"{len(m['scenes'])} scenes, {m['hours']} h, {rows} rows (aircraft-seconds), "
          f"splits {m['splits']}, {nmac} NMAC -> {args.out}")
    return 0
