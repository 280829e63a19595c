"""`sitl traffic`: pattern pilots alone: continuous arrivals and departures."""
from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path

from companion.airspace.airport import DEFAULT_AIRPORT, DEFAULT_PATTERN_RULES, PatternRules, load_airport
from companion.app.cli_util import compass_degrees, fraction, nonnegative_float, positive_float
from companion.errors import UsageError
from sitl.traffic.pilots import DEFAULT_PILOTS, PilotConfig



def add_parsers(sub) -> None:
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
    tf.set_defaults(run=cmd_traffic)


def cmd_traffic(args) -> int:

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
