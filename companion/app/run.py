"""`companion run --connect URL`: fly with an autopilot until stopped (or,
with --exit-when-landed, until landed)."""
from __future__ import annotations

import json
import logging
import os
import platform
import resource
import signal
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..aircraft import DEFAULT_RESPONSE, ApproachProfile, Performance
from ..airspace.airport import Airport, PatternRules, Runway, load_airport
from ..autonomy.approach import GoAroundRules
from ..autonomy.flight import planner_flight
from .costmap_cache import cached_costmap
from .loop import CompanionLoop, State
from ..autonomy.pilot import Landing, PlannerPilot
from .latency import percentile_ms
from ..link.mavlink import validate_url
from ..link.vehicle import LinkConfig, MavlinkVehicle
from ..sorts import load_planner_params, make_planner, PlannerParams, PlanningContext
from ..sorts import CostMap
from ..types import AircraftState
from .config import CompanionConfig
from ..config import ConfigError
from .records import DECISIONS, SUMMARY, TLOG, DecisionLog
from .restart import unfinished_flight
from .service import Notifier

log = logging.getLogger("companion")
OWN_ID = "OWN"


@dataclass
class Planning:
    """What a flight plans with, built from the config's files."""
    airport: Airport
    rules: PatternRules
    params: PlannerParams
    approach: ApproachProfile
    ctx: PlanningContext
    planner: object
    runway_needed: float = 0.0        # m: the shortest runway this type lands on at this field

    @staticmethod
    def from_files(airport: Path, rules: Path, params: Path, aircraft: Path, costmap: Path | None,
                   planner: str, response: str = DEFAULT_RESPONSE) -> "Planning":
        ap = load_airport(airport)
        # what this type can fly, how it responds, its runway time and approach gate
        perf = Performance.load(aircraft, response)
        # flown at this field's pattern altitude: its stall speed (true) and climb there
        pr = load_planner_params(params).for_aircraft(perf.at_altitude(ap.pattern_altitude), ApproachProfile.load(aircraft))
        needed = perf.runway_needed(ap.field_elevation)
        ap.usable_runways(needed)        # refused now, before a flight, if no runway is long enough
        pattern = PatternRules.load(rules)
        # a map file given, or the one built once for this airport and kept (4 s at every start otherwise)
        cm = CostMap.load(costmap, ap, pr.costmap) if costmap else cached_costmap(ap, pattern, pr.costmap)
        ctx = PlanningContext(pr, ap, pattern, cm)
        return Planning(ap, ctx.rules, pr, ApproachProfile.load(aircraft), ctx, make_planner(planner, ctx), needed)

    @staticmethod
    def build(cfg: CompanionConfig, planner_params: Path | None = None, costmap: Path | None = None) -> "Planning":
        return Planning.from_files(cfg.airport, cfg.pattern_rules, planner_params or cfg.planner_params,
                                   cfg.aircraft, costmap or cfg.costmap, cfg.planner, cfg.response)

    def start_flight(self, deadline_s: float, go_around: GoAroundRules = GoAroundRules()):
        # the pattern this type flies (its downwind extended as the aircraft file says), also after a go-around
        rules = replace(self.rules, base_extension=self.approach.base_extension)

        def start(runway: Runway, state: AircraftState) -> PlannerPilot:
            return planner_flight(self.ctx, OWN_ID, self.planner, runway, state, rules=rules,
                                  landing=Landing(self.airport, runway, self.approach, go_around),
                                  deadline_s=deadline_s, planner_errors_fatal=False)
        return start


def _rss_mb() -> float:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except (OSError, ValueError, IndexError):
        return float("nan")


class StatusLine:
    """One line per status interval (vehicle clock) and at every change of
    state, for a person watching the flight."""

    def __init__(self, out=sys.stdout):
        self.out = out
        self.last_state = None

    def show(self, s: dict, force: bool = False) -> None:
        if not force and s["state"] == self.last_state and s.get("_quiet"):
            return
        self.last_state = s["state"]
        near = s.get("nearest")
        near_txt = (f"nearest {near['id']} {near['distance_m'] / 1000:.1f} km {near['vertical_m']:+.0f} m"
                    if near else "no traffic")
        nd = s.get("next_decision_s")
        t = s.get("t")
        parts = [f"t={t:6.0f} s" if t is not None else "t=     - s", f"{s['state']:<10}",
                 f"{s['mode'] or '-':<8}",
                 f"next decision {nd:4.0f} s" if nd is not None else "next decision    -",
                 near_txt, f"last ACK {s['last_ack'] or '-'}", f"{s['decisions']} decisions"]
        if s.get("failsafe"):
            parts.append(f"FAILSAFE: {s['failsafe']}")
        print("companion: " + " | ".join(parts), file=self.out, flush=True)


def check_log_folder(folder: Path) -> Path:
    """A flight's own folder can be made here: new, or without a flight in it
    (two flights must not mix in one). Nothing is created."""
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--log-dir {folder}: is a file, expected a folder")
    if (folder / DECISIONS).exists():
        raise ConfigError(f"--log-dir {folder}: already holds a flight ({DECISIONS}); give a new folder")
    return folder


def log_folder(folder: Path) -> Path:
    """A flight's own folder, created (see check_log_folder)."""
    try:
        check_log_folder(folder).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"--log-dir {folder}: cannot create it ({exc.strerror or exc})") from None
    return folder


def new_flight_folder(root: Path) -> Path:
    """root/YYYYmmdd-HHMMSS, with -2, -3, ... when that second is taken
    (systemd restarts a crashed companion within the second)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    folder, n = root / stamp, 1
    while (folder / DECISIONS).exists():
        n += 1
        folder = root / f"{stamp}-{n}"
    return folder


def run(url: str, cfg: CompanionConfig, log_dir: Path | None = None, exit_when_landed: bool = False,
        max_wall_s: float | None = None, planner_params: Path | None = None,
        costmap: Path | None = None) -> int:
    # what can be refused without opening anything is refused before seconds of planning set-up,
    # and a refused start leaves no log folder behind
    validate_url(url)
    folder = check_log_folder(log_dir or new_flight_folder(cfg.log_dir))
    stop = {"signal": None}

    def on_signal(signum, frame):
        stop["signal"] = signum
    # from before the set-up's seconds: a stop then (systemd, Ctrl-C) ends the run with its summary,
    # not with a kill that leaves a flight folder without one
    handlers = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _fly(url, cfg, folder, stop, exit_when_landed, max_wall_s, planner_params, costmap)
    finally:
        for s_, h in handlers.items():
            signal.signal(s_, h)


def _fly(url: str, cfg: CompanionConfig, folder: Path, stop: dict, exit_when_landed: bool,
         max_wall_s: float | None, planner_params: Path | None, costmap: Path | None) -> int:
    airport = load_airport(cfg.airport)
    planning = Planning.build(cfg, planner_params, costmap)
    if stop["signal"] is not None:            # nothing opened yet: nothing to record
        print(f"companion: stopped by {signal.Signals(stop['signal']).name} during set-up", flush=True)
        return 0
    folder = log_folder(folder)
    # a flight this link's companion left when it was killed: the loop picks it up if it is this one
    previous = unfinished_flight(folder.parent, url, folder, cfg.loop.restart_window_s)
    link = MavlinkVehicle(LinkConfig(url, system=cfg.system_id, target_system=cfg.target_system,
                                     ack_timeout_s=cfg.ack_timeout_s, retries=cfg.command_retries,
                                     altitude_lead_s=cfg.altitude_lead_s,
                                     tlog=folder / TLOG, signing_key=cfg.signing_key),
                          airport.frame, airport.field_elevation, cfg.traffic)
    records = DecisionLog(folder)
    records.write({"type": "header", "connect": url, "config": cfg.source, "airport": str(cfg.airport),
                   "pattern_rules": str(cfg.pattern_rules), "planner": cfg.planner,
                   "planner_params": str(planner_params or cfg.planner_params), "aircraft": str(cfg.aircraft),
                   "response": cfg.response,
                   "costmap": str(costmap or cfg.costmap) if (costmap or cfg.costmap) else None,
                   "own_id": OWN_ID, "python": platform.python_version(), "pid": os.getpid(),
                   "started_unix_s": round(time.time(), 3),
                   "after_crash_of": previous.folder if previous else None})
    loop = CompanionLoop(link, time.monotonic, airport, planning.start_flight(cfg.deadline_s, cfg.go_around),
                         planning.approach, cfg.loop, records.write, OWN_ID, previous, planning.runway_needed)
    if previous is not None:
        print(f"companion: {previous.folder} was left unfinished in {previous.state} "
              f"(runway {previous.runway}, t={previous.t:.0f} s): picked up if it is this flight", flush=True)
    status = StatusLine()
    notify = Notifier(time.monotonic)             # systemd, when it started us
    print(f"companion: connecting to {url}; logs in {folder}", flush=True)
    notify.ready(f"connecting to {url}")
    wall0, cpu0 = time.monotonic(), time.process_time()
    next_status_t, state_seen, rss_peak = -1.0, None, 0.0
    latencies = []
    try:
        while stop["signal"] is None:
            loop.step(0.02)
            notify.alive()
            s = loop.status()
            notify.status(f"{s['state']}, mode {s['mode']}, {s['decisions']} decisions")
            t = s["t"]
            if s["state"] != state_seen or (t is not None and t >= next_status_t):
                status.show(s, force=True)
                state_seen = s["state"]
                next_status_t = (t or 0.0) + cfg.status_interval_s
                rss_peak = max(rss_peak, _rss_mb())
                link.flush()
            if loop.done and exit_when_landed:
                break
            if max_wall_s is not None and time.monotonic() - wall0 > max_wall_s:
                log.warning("stopping after %.0f s of wall time (--max-wall)", max_wall_s)
                break
    finally:
        notify.stopping()
        wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
        if loop.pilot is not None:
            latencies = [d.elapsed_s * 1000.0 for d in loop.pilot.decisions]
        summary = flight_summary(loop, link, latencies, wall, cpu, max(rss_peak, _rss_mb()))
        summary["stopped_by"] = (signal.Signals(stop["signal"]).name if stop["signal"] else
                                 "landed" if loop.done else "time limit")
        records.write(dict(type="summary", **summary))
        records.close()
        link.close()
        part = folder / (SUMMARY + ".part")          # whole or not at all: a kill mid-write
        part.write_text(json.dumps(summary, indent=2) + "\n")
        part.replace(folder / SUMMARY)
        # the handlers are restored by run() only after this: a SIGTERM while the summary is written
        # (self-play stops a companion that has just landed) must not kill it before it is on disk
    print(f"companion: {summary['state']} after {summary['decisions']} decisions "
          f"({summary['fallbacks']} fallbacks, {summary['failsafes']} failsafes); "
          f"CPU {summary['cpu_percent']:.0f} %, RSS {summary['rss_mb']:.0f} MB; logs in {folder}", flush=True)
    return 0


def flight_summary(loop: CompanionLoop, link: MavlinkVehicle, latencies: list[float], wall: float,
                   cpu: float, rss: float) -> dict:
    lat = np.array(latencies) if latencies else None
    link_lat = np.array(loop.tick_to_targets_ms) if loop.tick_to_targets_ms else None
    return {
        "state": loop.state.value, "landed": loop.state is State.LANDED,
        "runway": loop.runway.ident if loop.runway else None,
        "decisions": loop.decisions, "fallbacks": loop.fallbacks, "failsafes": loop.failsafes,
        "go_arounds": loop.go_arounds, "mission_retries": loop.mission_retries,
        "stream_reasks": loop.stream_reasks, "runway_changes": loop.runway_changes,
        # the guard between decisions: event-triggered decisions, escape manoeuvres
        "replans": loop.pilot.replans if loop.pilot else 0, "escapes": loop.pilot.escapes if loop.pilot else 0,
        "states": [list(c) for c in loop.changes],
        "decision_ms_p50": None if lat is None else percentile_ms(lat, 50),
        "decision_ms_p99": None if lat is None else percentile_ms(lat, 99),
        "decision_ms_max": None if lat is None else round(float(lat.max()), 2),
        # over the link: from the vehicle's second arriving to the decision's targets sent
        "tick_to_targets_ms_p50": None if link_lat is None else percentile_ms(link_lat, 50),
        "tick_to_targets_ms_p99": None if link_lat is None else percentile_ms(link_lat, 99),
        "commands": link.commander.stats.as_dict(),
        "link": dict(link.stats), "traffic": dict(link.traffic.counts),
        "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
        "cpu_percent": round(100.0 * cpu / wall, 1) if wall > 0 else 0.0,
        "rss_mb": round(rss, 1), "maxrss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }
