"""`sitl run`: a scenario on its own, for a companion, a person or hardware."""
from __future__ import annotations

import logging
import signal
import time
from dataclasses import replace
from pathlib import Path

from companion.errors import UsageError
from sitl.clock import ClockConfig
from sitl.scenario import load_scenario, parse_autopilot
from sitl.simulation import Simulation, SimulationFiles
from sitl.traffic.crowd import MAX_CROWD

log = logging.getLogger("sitl")


def clock_from_args(args) -> ClockConfig:
    if args.fast:
        speedup = None
    elif args.speedup is not None:
        if not args.speedup > 0:
            raise UsageError(f"--speedup must be > 0, got {args.speedup}")
        speedup = args.speedup
    else:
        speedup = 1.0
    timeout = getattr(args, "lockstep_timeout", None)
    if timeout is not None and not timeout > 0:
        raise UsageError(f"--lockstep-timeout must be > 0 s, got {timeout}")
    return ClockConfig(speedup=speedup, lockstep=args.lockstep,
                       **({} if timeout is None else {"lockstep_timeout_s": timeout}))


def with_endpoint(scenario, text: str):
    """`--endpoint URL` (the first MAVLink aircraft) or `--endpoint ID=URL`."""
    ident, _, url = text.rpartition("=") if "=" in text else ("", "", text)
    mav = [a for a in scenario.aircraft if a.controller == "mavlink"]
    if not mav:
        raise UsageError(f"--endpoint {text!r}: the scenario has no mavlink aircraft")
    target = mav[0] if not ident else next((a for a in mav if a.id == ident), None)
    if target is None:
        raise UsageError(f"--endpoint {text!r}: no mavlink aircraft {ident!r} "
                         f"(there are {', '.join(a.id for a in mav)})")
    if any(a.url == url for a in mav if a is not target):
        raise UsageError(f"--endpoint {text!r}: another aircraft already uses {url}")
    aircraft = tuple(replace(a, url=url) if a is target else a for a in scenario.aircraft)
    return replace(scenario, aircraft=aircraft)


def with_autopilot(scenario, text: str):
    """`--autopilot NAME` (the first MAVLink aircraft) or `--autopilot ID=NAME`."""
    ident, _, name = text.rpartition("=") if "=" in text else ("", "", text)
    autopilot, path = parse_autopilot(name, lambda why: UsageError(f"--autopilot {text!r}: {why}"))
    mav = [a for a in scenario.aircraft if a.controller == "mavlink"]
    if not mav:
        raise UsageError(f"--autopilot {text!r}: the scenario has no mavlink aircraft")
    target = mav[0] if not ident else next((a for a in mav if a.id == ident), None)
    if target is None:
        raise UsageError(f"--autopilot {text!r}: no mavlink aircraft {ident!r} "
                         f"(there are {', '.join(a.id for a in mav)})")
    if autopilot == "arduplane" and scenario.aircraft_params.arduplane is None:
        raise UsageError(f"--autopilot {text!r}: the aircraft file {scenario.aircraft_params.source} has no "
                         "[arduplane] section (the firmware's parameter files)")
    aircraft = tuple(replace(a, autopilot=autopilot, autopilot_path=path) if a is target else a
                     for a in scenario.aircraft)
    return replace(scenario, aircraft=aircraft)


def check_files(files: SimulationFiles) -> None:
    """Every file given read now, whether this scenario's traffic needs it or
    not: a wrong path or key is refused before anything starts, not ignored."""
    from companion.airspace.airport import PatternRules
    from companion.sorts import load_planner_params
    from sitl.traffic.pilots import PilotConfig
    PatternRules.load(files.pattern_rules)
    load_planner_params(files.planner_params)
    PilotConfig.load(files.pilots)


def run_scenario(args) -> int:
    scenario = load_scenario(args.scenario, args.airport)
    for text in args.endpoint or []:
        scenario = with_endpoint(scenario, text)
    for text in getattr(args, "autopilot", None) or []:
        scenario = with_autopilot(scenario, text)
    if args.duration is not None:
        if not args.duration > 0:
            raise UsageError(f"--duration must be > 0, got {args.duration}")
        scenario = replace(scenario, duration_s=args.duration)
    seed = getattr(args, "seed", None)
    if seed is not None:
        if seed < 0:
            raise UsageError(f"--seed must be >= 0, got {seed}")
        scenario = replace(scenario, seed=seed)
    crowd = getattr(args, "crowd", None)
    if crowd is not None:
        if not 0 <= crowd <= MAX_CROWD:
            raise UsageError(f"--crowd must be within 0..{MAX_CROWD} aircraft, got {crowd}")
        scenario = replace(scenario, crowd=replace(scenario.crowd, aircraft=crowd))
    out = args.out or Path("runs") / "sitl" / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    if (out / "summary.json").exists() or (out / "trajectory.csv").exists():
        raise UsageError(f"--out {out}: holds the outputs of another SITL run; give another folder "
                         f"(nothing was changed)")
    clock = clock_from_args(args)
    files = SimulationFiles(pattern_rules=args.pattern_rules, planner_params=args.params, pilots=args.pilots)
    check_files(files)
    sim = Simulation(scenario, out, clock, files=files)
    print(f"sitl: scenario {scenario.name} ({scenario.source}), runway {sim.runway.ident}, "
          f"{clock.describe()}, up to {scenario.duration_s:g} s", flush=True)
    for ident, url, sysid in sim.endpoints():
        print(f"sitl: {ident}: MAVLink endpoint {url} (sysid {sysid})", flush=True)
    for ident, v in sim.firmwares():
        link = "through the sim clock (lockstep)" if v.gate else "directly"
        print(f"sitl: {ident}: ArduPlane SITL (pid {v.process.pid}, {v.process.launch.binary}) flies it; "
              f"its SERIAL0 to {v.companion_url} {link}; a ground station on "
              f"tcp:127.0.0.1:{v.ground_station_port()}", flush=True)
    for r in sim.records.values():
        if r.endpoint is None and r.firmware is None:
            print(f"sitl: {r.spec.id}: {r.spec.controller} traffic", flush=True)
    if sim.crowd:
        c = scenario.crowd
        print(f"sitl: a crowd of {len(sim.crowd)} aircraft holding {c.inner_nm:g}-{c.outer_nm:g} nm out at "
              f"{c.altitude_ft[0]:.0f}-{c.altitude_ft[1]:.0f} ft", flush=True)

    def stop(signum, frame):
        log.info("signal %d: stopping", signum)
        sim.stop()
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        summary = sim.run(stop_when_done=not args.keep_running)
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    for a in summary["aircraft"]:
        extra = f" ({a['crash']['reason']})" if a["crash"] else ""
        print(f"sitl: {a['id']}: {a['outcome']}{extra}", flush=True)
    print(f"sitl: {summary['sim_s']:.0f} s simulated in {summary['wall_s']:.1f} s; "
          f"outputs in {out}", flush=True)
    return 0
