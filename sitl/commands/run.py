"""`sitl run / bench`: the SITL on its own (`sitl run`) and its speed (`sitl bench`)."""
from __future__ import annotations

import json
from pathlib import Path

from companion.airspace.airport import DEFAULT_PATTERN_RULES
from companion.app.cli_util import positive_float
from companion.sorts import DEFAULT_SORTS_PARAMS
from sitl.commands.args import int_list
from sitl.scenario import DEFAULT_SCENARIO
from sitl.traffic.pilots import DEFAULT_PILOTS



def add_parsers(sub) -> None:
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
    rn.add_argument("--airport", type=Path, metavar="FILE",
                    help="fly the scenario at this airport instead of its own: air starts keep their bearing, "
                         "distance and height above the field; the runway follows from its runways and the wind")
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
    rn.set_defaults(run=cmd_run)
    bn = sub.add_parser("bench", help="real-time factor of the JSBSim world, 1 and 6 aircraft")
    bn.add_argument("--sim-seconds", type=positive_float, default=300.0)
    bn.add_argument("--aircraft", type=int_list, default=[1, 6])
    bn.set_defaults(run=cmd_bench)


def cmd_run(args) -> int:
    from sitl.runner import run_scenario
    return run_scenario(args)


def cmd_bench(args) -> int:
    from sitl.experiments.bench import bench
    print(json.dumps(bench(args.aircraft, args.sim_seconds), indent=2))
    return 0
