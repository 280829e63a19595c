"""`sitl primitive-fidelity / autotune`: the primitives flown by an autopilot against the planner's prediction, and ArduPlane's AUTOTUNE."""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path


from companion.aircraft import DEFAULT_RESPONSE, Performance
from companion.airspace.airport import DEFAULT_AIRPORT, load_airport
from companion.errors import UsageError
from companion.sorts import DEFAULT_SORTS_PARAMS, load_planner_params
from sitl.commands.args import firmware_binary, index_list
from sitl.vehicle.aircraft_params import DEFAULT_AIRCRAFT, AircraftParams



def add_parsers(sub) -> None:
    pf = sub.add_parser("primitive-fidelity",
                        help="fly every primitive through the guided autopilot in JSBSim; errors against the planner")
    pf.add_argument("--params", type=Path, default=DEFAULT_SORTS_PARAMS, help="planner parameters (the primitives)")
    pf.add_argument("--aircraft-params", type=Path, default=DEFAULT_AIRCRAFT)
    pf.add_argument("--airport", type=Path, default=DEFAULT_AIRPORT)
    pf.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    pf.add_argument("--ideal", action="store_true",
                    help="predict with the ideal primitives (no aircraft response, every primitive flyable)")
    pf.add_argument("--actions", type=index_list, help="only these primitive indices (e.g. 0,140,203)")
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
    pf.set_defaults(run=cmd_primitive_fidelity)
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
    at.set_defaults(run=cmd_autotune)


def cmd_primitive_fidelity(args) -> int:
    import numpy as np

    from sitl.experiments.fidelity import cases, rescore, summarise
    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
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
                                  firmware_binary(args.autopilot, aircraft))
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
    gains = autotune(aircraft, load_airport(args.airport), firmware_binary(args.autopilot, aircraft), args.out, args.level,
                     args.roll_s, args.pitch_s, args.throttle)
    print(f"# AUTOTUNE level {args.level}: {args.roll_s:g} s of roll and {args.pitch_s:g} s of pitch reversals")
    print(parm_lines(gains), end="")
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
    from tqdm import tqdm
    from sitl.experiments.fidelity import sweep
    with tqdm(total=len(work), desc="primitives", unit="run", disable=None, file=sys.stderr) as bar:
        if binary is not None:
            from sitl.experiments.firmware_fidelity import sweep as firmware_sweep
            args.out.mkdir(parents=True, exist_ok=True)
            return firmware_sweep(airport, aircraft, prims, params.executor_lead, work, binary,
                                  args.jobs, args.out, bar.update)
        return sweep(airport, aircraft, prims, params.executor_lead, work, args.jobs, bar.update)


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
