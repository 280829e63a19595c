"""`sitl landings`: AUTO landings from a final approach in a set of winds."""
from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path

from companion.airspace.airport import DEFAULT_AIRPORT, load_airport
from companion.app.cli_util import positive_int
from companion.errors import UsageError
from sitl.vehicle.aircraft_params import DEFAULT_AIRCRAFT, AircraftParams



def add_parsers(sub) -> None:
    ld = sub.add_parser("landings", help="AUTO landings from a final approach in a set of winds")
    ld.add_argument("--runway", default="26")
    ld.add_argument("--final-nm", type=float, default=3.0)
    ld.add_argument("--turbulence", choices=("none", "light", "moderate", "severe"), default="none")
    ld.add_argument("--seeds", type=positive_int, default=1, metavar="N",
                    help="fly every wind N times, each with its own turbulence (gusts) seed 1..N")
    ld.add_argument("--airport", type=Path, default=DEFAULT_AIRPORT)
    ld.add_argument("--aircraft-params", type=Path, default=DEFAULT_AIRCRAFT)
    ld.set_defaults(run=cmd_landings)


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
