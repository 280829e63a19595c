"""The paper's self-play experiment in a world of our own (§Self-Play).

Each episode spawns N agents on a circle around the airport at distinct
bearings, inbound above pattern altitude, every one flown by its own
in-process planner; all land on the runway the wind makes active. Every
world tick, every pair of airborne agents is checked for separation at
equal times. An agent's outcome is `los` if it ever lost separation (the
paper's 0.2 km horizontal) and otherwise how its flight ended: `success`
(crossed the landing gate), `offtrack`, `ground` (flew into the terrain)
or `timeout`. NMAC and the 0.3-km loss are reported beside it.
"""
from __future__ import annotations

import math
from functools import cached_property
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from companion import units
from companion.rules import right_of_way
from companion.aircraft import Performance, response_for
from companion.airspace.airport import Airport, PatternRules
from companion.airspace.arrivals import ring_arrival, ring_bearings
from companion.autonomy.flight import planner_flight
from companion.autonomy.monitor import SeparationMonitor
from companion.autonomy.pilot import Landing, PlannerPilot
from companion.app.latency import percentile_ms
from companion.geo import wind_vector
from companion.sorts import PlannerParams, PlanningContext, make_planner
from companion.sorts import CostMap

from sitl.vehicle.aircraft_params import AircraftParams
from sitl.experiments.backends import map_jobs, map_jobs_as_done
from sitl.experiments.metrics import count_orbits, reference_length, track_length
from sitl.experiments.stats import wilson
from sitl.experiments.companions import CompanionProcess, free_udp_port
from sitl.traffic.controllers import ArduPlaneControlled, MavlinkControlled, PlannedFlight, RolloutController, TrafficController
from sitl.experiments.config import PILOTS, SelfPlayConfig
from sitl.vehicle.ground_contact import touchdown_summary
from sitl.mavlink.lockstep import LINGER_S, Lockstep
from sitl.vehicle.kinematic import KinematicAircraft
from sitl.traffic.avoidance import AvoidanceParams, AvoidingPilot
from sitl.traffic.pilots import PatternPilot, PilotConfig, PilotStyle
from sitl.world import World
from sitl.world_runner import WorldRunner

OUTCOMES = ("success", "los", "timeout", "offtrack", "ground")
FIRMWARE_LINGER_S = 20.0          # simulated s after the last stop when a firmware flies (below)


@dataclass
class AgentRecord:
    id: str
    spawn_bearing_deg: float
    spawn_height_ft_agl: float
    planner: str                                  # who flies it: sorts | ablation | pattern
    track: list = field(default_factory=list)     # positions at every tick
    end: str | None = None                        # how the flight ended
    end_time: float | None = None
    threshold_height_ft: float | None = None      # crossing height of a landing
    decisions_ms: list = field(default_factory=list)
    go_arounds: int = 0                           # gate crossings not established to land (jsbsim world; the
                                                  # count for an agent whose controller keeps none: a companion)


@dataclass
class PairRecord:
    """A pair's first entry into one separation volume, and who had to
    keep clear by the right-of-way rules at that moment."""
    a: str
    b: str
    volume: str
    t: float
    distance_m: float
    gives_way: tuple[str, ...]
    rule: str


@dataclass(frozen=True, kw_only=True)      # eighteen fields: by name, never by position
class Setup:
    """What every episode of a run shares (built once per process)."""
    airport: Airport
    rules: PatternRules
    params: PlannerParams
    config: SelfPlayConfig
    costmap: CostMap
    planner: str
    pilots: PilotConfig | None = None     # for the planners "pattern" and "pattern-avoid"
    world: str = "kinematic"              # or "jsbsim", or "mavlink" (jsbsim, some agents flown by companions)
    aircraft: AircraftParams | None = None   # for the jsbsim and mavlink worlds
    companions: int = 1                   # mavlink world: agents A1..An flown by companion processes
    work_dir: Path | None = None          # mavlink world: the companions' logs (and the cost map file)
    costmap_file: Path | None = None      # mavlink world: the cost map the companions load
    params_file: Path | None = None       # mavlink world: the planner parameters they load
    mix: tuple[str, ...] | None = None    # mixed traffic: agent i (A1, A2, ...) flown by planner mix[i]
    turbulence: str = "none"              # jsbsim world: none | light | moderate | severe
    avoidance: AvoidanceParams | None = None   # "pattern-avoid": ArduPlane's AVD_* (None: its defaults)
    autopilot: str = "sitl"               # mavlink world: who flies the companions' aircraft (sitl or arduplane)
    autopilot_path: Path | None = None    # arduplane: the firmware binary

    @property
    def response(self) -> str:
        """The companions' response model: the one measured on their autopilot."""
        return response_for(self.autopilot)

    @cached_property
    def runway_needed(self) -> float:
        """m: the aircraft's landing at this field (0 without an aircraft file: the kinematic world);
        the aircraft file read once per setup, not once per episode."""
        if self.aircraft is None:
            return 0.0
        return Performance.load(self.aircraft.source).runway_needed(self.airport.field_elevation)

    def planner_of(self, index: int) -> str:
        return self.mix[index] if self.mix else self.planner

    @property
    def label(self) -> str:
        """The run's name: its planner, or its mix (sorts:1,pattern:3)."""
        if not self.mix:
            return self.planner
        kinds = list(dict.fromkeys(self.mix))
        return ",".join(f"{k}:{self.mix.count(k)}" for k in kinds)


def run_episode(setup: Setup, agents: int, seed: int, episode: int) -> dict:
    cfg, ap, rules, params = setup.config, setup.airport, setup.rules, setup.params
    rng = np.random.default_rng([seed, episode])
    wind_speed = float(rng.uniform(*cfg.wind_speed))
    wind_from = cfg.wind_from if cfg.wind_from is not None else float(rng.uniform(0, 2 * math.pi))
    wind = wind_vector(wind_from, wind_speed)
    jsbsim = setup.world in ("jsbsim", "mavlink")
    # on flight dynamics the landing rolls out: only runways the type can stop on (the kinematic world ends at the gate)
    runway = ap.active_runway(wind, setup.runway_needed if jsbsim else 0.0)
    mavlink = setup.world == "mavlink"
    endpoints, companions = {}, {}
    world = World(wind, JSBSIM_TICK_S if jsbsim else cfg.dt)
    records: dict[str, AgentRecord] = {}
    controllers = {}
    paths = {}
    style_rng = np.random.default_rng([seed, episode, 1])   # spawns stay the same for every planner
    for i, b in enumerate(ring_bearings(rng, agents, cfg.min_bearing_separation)):
        h = float(rng.uniform(*cfg.spawn_height))
        kind = setup.planner_of(i)
        # every agent draws its pilot style, flown or not: pilot A3 of a mixed run is
        # pilot A3 of the all-pilot run of the same seed
        style = PilotStyle.draw(style_rng, rules, setup.pilots) if setup.pilots is not None else None
        start = ring_arrival(ap, b, cfg.spawn_radius, h, cfg.spawn_airspeed)
        ident = f"A{i + 1}"
        # on c172p dynamics every aircraft flies the type's pattern (the downwind extended)
        own_rules = replace(rules, base_extension=setup.aircraft.approach.base_extension) if jsbsim else rules
        paths[ident] = ap.pattern_path(runway, start, own_rules)
        if mavlink and i < setup.companions:
            companions[ident] = None                          # flown over MAVLink (below)
        elif kind in PILOTS:
            if style is None:
                raise ValueError(f"planner {kind!r} needs the pilots configuration")
            if setup.world == "jsbsim":
                style = style.with_base_extension(setup.aircraft.approach.base_extension)
            controllers[ident] = PatternPilot(ident, ap, style, setup.pilots, start, runway)
            if kind == "pattern-avoid":          # with ArduPlane's ADS-B avoidance on top
                controllers[ident] = AvoidingPilot(controllers[ident], setup.avoidance or AvoidanceParams())
        else:
            ctx = PlanningContext(params, ap, rules, setup.costmap)
            controllers[ident] = planner_flight(ctx, ident, make_planner(kind, ctx), runway, start, rules=own_rules,
                                                path=paths[ident], period_s=1.0 if jsbsim else cfg.dt,
                                                landing=Landing(ap, runway, setup.aircraft.approach) if jsbsim else None)
        if ident in companions and setup.autopilot == "arduplane":
            # the companion first: the firmware boots until its companion is heard
            companions[ident] = _companion(setup, ident, seed, episode).start()
            fdm = _firmware_aircraft(setup, ident, start, wind, seed, episode, i, companions[ident])
            controller = ArduPlaneControlled(fdm, cfg.runway_occupancy_s)
        elif ident in companions:
            fdm = _jsbsim_aircraft(setup, ident, start, wind, seed, episode, i)
            controller = MavlinkControlled(fdm, cfg.runway_occupancy_s)
            endpoints[ident], companions[ident] = _companion_link(setup, ident, fdm, world, i, seed, episode)
        elif jsbsim:
            fdm = _jsbsim_aircraft(setup, ident, start, wind, seed, episode, i)
            controller = TrafficController(controllers[ident], fdm, runway, 1.0,
                                           cfg.runway_occupancy_s)
        elif isinstance(controllers[ident], PlannerPilot):
            fdm, controller = KinematicAircraft(start), PlannedFlight(controllers[ident])
        else:
            fdm, controller = KinematicAircraft(start), controllers[ident]
        world.add(ident, fdm, controller, runway.ident)
        records[ident] = AgentRecord(ident, round(math.degrees(b), 1), round(units.m_to_ft(h)), kind)
        records[ident].track.append(start.position.tolist())

    max_time = cfg.max_steps * params.primitives.duration
    separation = SeparationMonitor((cfg.los, cfg.los_wide, cfg.nmac, cfg.wcv))
    separation.start({a.id: a.state.position for a in world.active()})
    before = {a.id: a.state.position for a in world.active()}
    def flying() -> bool:        # in the jsbsim world, landings are flown to the stop too
        return any(a.airborne or (jsbsim and not a.fdm.landed and a.fdm.crash is None)
                   for a in world.active())

    lockstep = Lockstep(endpoints, alive=lambda ident: companions[ident].running)
    runner = WorldRunner(world, endpoints, lockstep if endpoints else None)
    pairs: list[PairRecord] = []
    try:
        for proc in companions.values():
            if not proc.started:
                proc.start()
        lockstep.start(world.time)
        _fly_episode(runner, setup, records, separation, before, flying, max_time, jsbsim, pairs)
    finally:
        for proc in companions.values():
            proc.stop()
        for ep in endpoints.values():
            ep.close()
        for a in world.aircraft.values():
            if hasattr(a.fdm, "close"):
                a.fdm.close()
    out = _episode_record(setup, world, records, separation, controllers, companions, paths, runway,
                          wind_from, wind_speed, seed, episode, jsbsim)
    out["pairs"] = [asdict(p) for p in pairs]
    for a in out["agents"]:          # a companion the sim stopped waiting for flew out of lockstep
        if a["id"] in companions:
            gate = getattr(world.aircraft[a["id"]].fdm, "gate", None)     # a firmware's own lockstep
            released = gate.released > 0 if gate is not None else a["id"] in lockstep.off
            a["lockstep_released"] = released and not _landed_first(world, a["id"])
    return out


def _landed_first(world, ident: str) -> bool:
    """Let go because its companion ended after the landing (that is normal)."""
    fdm = world.aircraft[ident].fdm
    return fdm.landed or fdm.crash is not None


def _fly_episode(runner: WorldRunner, setup, records, separation, before, flying, max_time, jsbsim,
                 pairs) -> None:
    cfg, ap, rules, world = setup.config, setup.airport, setup.rules, runner.world
    while flying() and world.time < max_time - 1e-9:
        if not runner.tick() and jsbsim:
            continue              # outcomes and separation once per second, as in the kinematic world
        now = [a for a in world.active() if a.airborne]
        for a in now:
            records[a.id].track.append(a.state.position.tolist())
        for check in separation.update(world.time, {a.id: a.state.position for a in now}):
            _judge_pair(world, setup.airport, check, pairs)
        for a in now:
            seg = np.stack([before[a.id], a.state.position])
            end = None
            runway = ap.runway(a.goal)
            if jsbsim and a.fdm.crash is not None:
                end = "ground"
            elif jsbsim and a.controller.landing and a.fdm.landed:
                # handed over, stopped on the runway, no crash, but the threshold was crossed
                # still turning onto the centreline (not through the gate): landed all the same
                end = "success"
            elif runway.gate_crossing(seg[None], rules.gate, ap.field_elevation)[0]:
                end = "success"
                if jsbsim and not a.controller.landing:
                    # through the gate but never established on a short final: no
                    # landing from there; its pilot (or planner) goes around
                    end = None
                    records[a.id].go_arounds += 1
                u0, _ = runway.to_runway(seg[0, 0], seg[0, 1])
                u1, _ = runway.to_runway(seg[1, 0], seg[1, 1])
                z = seg[0, 2] + (seg[1, 2] - seg[0, 2]) * float(-u0 / (u1 - u0))
                records[a.id].threshold_height_ft = round(units.m_to_ft(z - ap.field_elevation))
            elif a.state.alt < ap.field_elevation:
                end = "ground"
            elif math.hypot(a.state.east, a.state.north) > cfg.offtrack_radius:
                end = "offtrack"
            if end == "success" and jsbsim:   # the AUTO landing flies it to a stop, then it taxis clear
                a.airborne = False
            elif end == "success":            # it lands and occupies the runway for a while
                a.airborne = False
                a.controller = RolloutController(runway, ap.field_elevation, world.time,
                                                 cfg.runway_occupancy_s)
            elif end:
                a.active = False
            if end:
                records[a.id].end, records[a.id].end_time = end, world.time
        before.clear()
        before.update({a.id: a.state.position for a in world.active()})
    for a in world.active():
        if a.airborne:
            records[a.id].end, records[a.id].end_time = "timeout", world.time
    firmware = setup.autopilot == "arduplane" and setup.companions > 0
    if (runner.endpoints or firmware) and not flying():
        # every aircraft down: linger, as `sitl run` does, so that a companion whose aircraft
        # stopped last sees the stop and the disarm (it ended LANDING in 5 of 20 episodes); the
        # firmware's aircraft longer: its brakes eased near the stop, it disarms LAND_DISARMDELAY
        # after its own "landed", and its companion saw neither within 5 s
        runner.linger(FIRMWARE_LINGER_S if firmware else LINGER_S)


def _episode_record(setup, world, records, separation, controllers, companions, paths, runway,
                    wind_from, wind_speed, seed, episode, jsbsim) -> dict:
    cfg = setup.config
    if jsbsim:                   # through the gate, then crashed on the landing: not a success
        for ident, rec in records.items():
            if rec.end == "success" and world.aircraft[ident].fdm.crash is not None:
                rec.end = "ground"

    landings = sorted((r.end_time, r.id) for r in records.values() if r.end == "success")
    gap = {ident: (t - landings[k - 1][0] if k else None) for k, (t, ident) in enumerate(landings)}
    out_agents = []
    for ident, rec in records.items():
        if ident in companions:            # decided in the companion process, over the link
            rec.decisions_ms = [d["latency_ms"] for d in companions[ident].records("decision")]
        else:
            rec.decisions_ms = [d.elapsed_s * 1000.0 for d in getattr(controllers[ident], "decisions", [])]
        events = ([[r["t"], r["what"]] for r in companions[ident].records("event")] if ident in companions
                  else [[t, e] for t, e in getattr(controllers[ident], "events", [])])
        track = np.array(rec.track)
        ref_err = float(np.mean(paths[ident].distance_to(track))) / 1000.0
        los = separation.entered(ident, cfg.los.name)
        closest = separation.closest(ident)
        flown_km = track_length(rec.track) / 1000.0
        reference_km = reference_length(paths[ident]) / 1000.0
        out_agents.append({
            "id": ident, "planner": rec.planner,
            "outcome": "los" if los else (rec.end or "timeout"), "end": rec.end,
            "end_time_s": rec.end_time,
            "spawn_bearing_deg": rec.spawn_bearing_deg, "spawn_height_ft_agl": rec.spawn_height_ft_agl,
            "los": los, "los_300m": separation.entered(ident, cfg.los_wide.name),
            "nmac": separation.entered(ident, cfg.nmac.name),
            "wcv": separation.entered(ident, cfg.wcv.name),
            # seconds inside each volume of anyone (the monitor runs once a second)
            "los_s": separation.time_inside(ident, cfg.los.name),
            "wcv_s": separation.time_inside(ident, cfg.wcv.name),
            "flight_time_s": rec.end_time if rec.end == "success" else None,
            "track_km": round(flown_km, 3), "reference_km": round(reference_km, 3),
            "track_ratio": round(flown_km / reference_km, 4) if rec.end == "success" and reference_km > 0 else None,
            "orbits": count_orbits(rec.track, 1.0 if jsbsim else cfg.dt),
            "min_separation_m": None if closest is None else round(closest, 1),
            "steps": len(rec.decisions_ms), "reference_error_km": round(ref_err, 4),
            "threshold_height_ft": rec.threshold_height_ft, "landing_gap_s": gap.get(ident),
            # the pilot's own count where it keeps one (gate, missed approach, off the landing):
            # in-process, or the companion's summary
            "go_arounds": ((companions[ident].summary() or {}).get("go_arounds", rec.go_arounds)
                           if ident in companions else getattr(controllers.get(ident), "go_arounds", rec.go_arounds)),
            "decision_ms": [round(x, 2) for x in rec.decisions_ms],
            "events": events,
            "flown_by": "companion" if ident in companions else "in-process",
            "replans": _count_events(events, "re-plan"), "escapes": _count_events(events, "escape"),
            "touchdown": (_touchdown(setup.airport, world.aircraft[ident].fdm.monitor.last_touchdown)
                          if jsbsim else None),
            "crash": (world.aircraft[ident].fdm.crash.reason
                      if jsbsim and world.aircraft[ident].fdm.crash else None),
            "los_points": ([separation.first_loss[ident][cfg.los.name]] if los else []),
            "track": [[round(v, 1) for v in p] for p in rec.track[::5]] + [[round(v, 1) for v in rec.track[-1]]],
            "reference": [[round(v, 1) for v in p] for p in paths[ident].points[::5].tolist()],
        })
    return {"episode": episode, "seed": seed, "runway": runway.ident,
            "pair_closest_m": [[a, b, round(d, 1)] for (a, b), d in sorted(separation.pair_closest.items())],
            "wind_from_deg": round(math.degrees(wind_from) % 360, 1),
            "wind_kt": round(units.mps_to_kt(wind_speed), 1), "agents": out_agents}


def _touchdown(airport, td) -> dict | None:
    """The last touchdown, and where on its runway: metres past the threshold
    and off the centreline."""
    out = touchdown_summary(td)
    if out is not None and td.runway is not None:
        u, v = airport.runway(td.runway).to_runway(td.east, td.north)
        out.update(past_threshold_m=round(float(u), 1), off_centreline_m=round(float(v), 1))
    return out


def _judge_pair(world, airport, check, pairs: list) -> None:
    """Record each volume a pair enters for the first time, with who had
    to give way at that second (14 CFR 91.113)."""
    seen = {(p.a, p.b, p.volume) for p in pairs}
    new = [v for v in sorted(check.violated) if (check.a, check.b, v) not in seen]
    if not new:
        return
    wa, wb = world.aircraft[check.a], world.aircraft[check.b]
    verdict = right_of_way.judge(check.a, wa.state, airport.runway(wa.goal),
                                 check.b, wb.state, airport.runway(wb.goal))
    for v in new:
        pairs.append(PairRecord(check.a, check.b, v, check.t, round(check.distance, 1),
                                verdict.gives_way, verdict.rule))


def _count_events(events, prefix: str) -> int:
    """Event-triggered decisions and escapes, from the pilot's events."""
    return sum(1 for _, what in events if what.startswith(prefix + ":"))


JSBSIM_TICK_S = 0.05


def _companion_link(setup: Setup, ident: str, fdm, world, index: int, seed: int, episode: int):
    """A vehicle endpoint on a free loopback port (its own system id, ADS-B
    of every other aircraft as ArduPilot forwards it), and the companion
    process that will fly through it."""
    from sitl.mavlink.adsb import icao_for
    from sitl.mavlink.endpoint import EndpointConfig, VehicleEndpoint
    port = free_udp_port()
    ep = VehicleEndpoint(fdm, world, f"udpout:127.0.0.1:{port}", sysid=index + 1,
                         config=EndpointConfig(), seed=seed * 1000 + episode * 10 + index, icao=icao_for(ident))
    ep.lockstep = True
    return ep, _companion(setup, ident, seed, episode, port)


def _companion(setup: Setup, ident: str, seed: int, episode: int, port: int | None = None) -> CompanionProcess:
    """The companion process of one agent, listening on `port` (a free one)."""
    folder = (setup.work_dir or Path("runs/selfplay")) / "companions" / f"s{seed}_e{episode:03d}_{ident}"
    return CompanionProcess(port or free_udp_port(), folder, setup.costmap_file, setup.params_file,
                            planner=setup.planner, response=setup.response)


def _firmware_aircraft(setup: Setup, ident: str, start, wind, seed: int, episode: int, index: int,
                       companion: CompanionProcess):
    """The c172p flown by the ArduPlane firmware, its MAVLink gated to the
    companion's port on the sim clock, booted on a straight flight to the spawn."""
    from sitl.arduplane.vehicle import ArduPlaneVehicle
    from sitl.mavlink.adsb import icao_for
    from sitl.vehicle.jsbsim_fdm import Turbulence
    v = ArduPlaneVehicle(ident, setup.aircraft, setup.airport,
                         int(np.random.default_rng([seed, episode, 2, index]).integers(1, 2**31)),
                         Turbulence.named(setup.turbulence, float(np.hypot(*wind))),
                         settings=setup.aircraft.arduplane, binary=setup.autopilot_path,
                         companion_url=f"udpout:127.0.0.1:{companion.port}", lockstep=True,
                         sysid=index + 1, out_dir=companion.log_dir, icao=icao_for(ident))
    try:
        v.start_air(start, wind)
        if not companion.running:
            raise RuntimeError(f"{ident}'s companion ended before the flight: {companion.last_line()}")
    except BaseException:
        v.close()
        raise
    return v


def _jsbsim_aircraft(setup: Setup, ident: str, start, wind, seed: int, episode: int, index: int):
    """A c172p trimmed at the spawn (its airspeed taken as calibrated), with its
    own turbulence seed; steady air as in the kinematic world, or the run's
    Dryden turbulence (MIL-F-8785C continuous gusts) scaled by the wind."""
    from sitl.vehicle.jsbsim_fdm import Turbulence
    from sitl.vehicle.jsbsim_vehicle import JSBSimVehicle
    v = JSBSimVehicle(ident, setup.aircraft, setup.airport,
                      seed=int(np.random.default_rng([seed, episode, 2, index]).integers(1, 2**31)),
                      turbulence=Turbulence.named(setup.turbulence, float(np.hypot(*wind))))
    v.start_air(start, wind)
    return v


# -- running many ---------------------------------------------------------------
def run_episodes(setup: Setup, agents: int, episodes: int, seed: int, jobs: int = 1,
                 progress=None, backend: str = "local", address: str | None = None) -> list[dict]:
    """Run episodes (in parallel processes when jobs > 1, or as Ray tasks);
    results come back in episode order and depend on neither `jobs` nor
    the backend."""
    return list(iter_episodes(setup, agents, range(episodes), seed, jobs, progress, backend, address))


def iter_episodes(setup: Setup, agents: int, numbers, seed: int, jobs: int = 1,
                  progress=None, backend: str = "local", address: str | None = None):
    """The episodes `numbers`, each yielded as soon as it and those before
    it are done (so a run can keep them on disk as it goes)."""
    work = [(agents, seed, e) for e in numbers]
    return map_jobs(run_episode, setup, work, jobs, progress, backend, address)


def iter_table(runs: list[tuple[Setup, int, list[int]]], seed: int, jobs: int = 1, progress=None,
               backend: str = "local", address: str | None = None):
    """The episodes of several runs (setup, agents, episode numbers) on one
    set of workers, the longest first, so that no worker idles at the end of
    one run while another's remain: yields (run index, episode) as each
    finishes. An episode's length is taken as its agent count (each flies
    until it lands), the searching planners before the rule-based pilots."""
    work = [(r, agents, seed, e) for r, (_, agents, numbers) in enumerate(runs) for e in numbers]
    work.sort(key=lambda job: (-job[1], runs[job[0]][0].planner in PILOTS))      # stable: then as asked
    setups = [setup for setup, _, _ in runs]
    for k, ep in map_jobs_as_done(run_episode, setups, work, jobs, progress, backend, address):
        yield work[k][0], ep


def summarise(results: list[dict], planner: str, agents: int, seed: int, wall_s: float,
              runway_occupancy_s: float = 30.0, world: str = "kinematic", only: str | None = None) -> dict:
    """The run's rates (each with its 95 % Wilson interval in `ci95`) and
    figures; `only` keeps the agents one planner flew (a mixed run's rows)."""
    recs = [a for ep in results for a in ep["agents"] if only is None or a.get("planner") == only]
    n = max(len(recs), 1)
    intervals = {}

    def frac(name, pred):
        k = sum(1 for a in recs if pred(a))
        intervals[name] = [round(x, 4) for x in wilson(k, len(recs))]
        return round(k / n, 4)
    ok = [a["reference_error_km"] for a in recs if a["outcome"] == "success"]
    times = np.array([t for a in recs for t in a["decision_ms"]])
    seps = [a["min_separation_m"] for a in recs if a["min_separation_m"] is not None]
    heights = [a["threshold_height_ft"] for a in recs if a.get("threshold_height_ft") is not None]
    gaps = [a["landing_gap_s"] for a in recs if a.get("landing_gap_s") is not None]
    summary = {"planner": only or planner, "world": world, "agents": agents,
               "episodes": len(results), "agent_flights": len(recs), "seed": seed}
    for o in OUTCOMES:
        summary[o] = frac(o, lambda a, o=o: a["outcome"] == o)
    summary.update({
        "nmac": frac("nmac", lambda a: a["nmac"]),
        "los_300m": frac("los_300m", lambda a: a["los_300m"]),
        "reference_error_km": round(float(np.mean(ok)), 4) if ok else None,
        "decision_ms_p50": percentile_ms(times, 50),
        "decision_ms_p99": percentile_ms(times, 99),
        "decisions": int(len(times)),
        "min_separation_m_median": round(float(np.median(seps)), 1) if seps else None,
        "threshold_height_ft_median": float(np.median(heights)) if heights else None,
        "threshold_height_ft_max": float(np.max(heights)) if heights else None,
        # landings that crossed the threshold while the one before was still on the runway
        "close_landings": frac("close_landings", lambda a: a.get("landing_gap_s") is not None
                               and a["landing_gap_s"] < runway_occupancy_s),
        "landing_gap_s_min": float(np.min(gaps)) if gaps else None,
        # the guard between decisions: event-triggered decisions and escapes, per agent and in all
        "replans_per_agent": round(sum(a.get("replans", 0) for a in recs) / n, 3),
        "escapes": int(sum(a.get("escapes", 0) for a in recs)),
        "go_arounds": int(sum(a.get("go_arounds", 0) for a in recs)),
        "wall_s": round(wall_s, 1),
    })
    summary.update(aviation_metrics(results, recs, frac))
    summary["ci95"] = intervals
    return summary


def aviation_metrics(results: list[dict], recs: list[dict], frac) -> dict:
    """Beside the paper's LoS, what aviation counts (older records without
    them give None): well-clear violations (DO-365 terminal area) and the
    time spent in them and in LoS, the closest approach of every pair, and
    the efficiency of the flights that landed."""
    n = max(len(recs), 1)
    if not recs or "wcv" not in recs[0]:
        return {}
    ids = {a["id"] for a in recs}
    pairs = np.array([d for ep in results for a, b, d in ep.get("pair_closest_m", [])
                      if a in ids or b in ids], dtype=float)
    landed = [a for a in recs if a["outcome"] == "success"]
    times = [a["flight_time_s"] for a in landed if a.get("flight_time_s") is not None]
    ratios = [a["track_ratio"] for a in landed if a.get("track_ratio") is not None]

    def pct(q):
        return round(float(np.percentile(pairs, q)), 1) if len(pairs) else None
    return {
        "wcv": frac("wcv", lambda a: a["wcv"]),
        "wcv_s_per_agent": round(sum(a["wcv_s"] for a in recs) / n, 2),
        "los_s_per_agent": round(sum(a["los_s"] for a in recs) / n, 2),
        "pair_closest_m": {"pairs": int(len(pairs)), "min": pct(0), "p1": pct(1), "p5": pct(5),
                           "p50": pct(50)},
        "flight_time_s_median": round(float(np.median(times)), 1) if times else None,
        # where the landings touched down (the jsbsim worlds): off the centreline, past the threshold
        **_touchdowns(landed),
        "track_ratio_mean": round(float(np.mean(ratios)), 4) if ratios else None,
        "go_arounds_per_agent": round(sum(a.get("go_arounds", 0) for a in recs) / n, 3),
        "orbits_per_agent": round(sum(a.get("orbits", 0) for a in recs) / n, 3),
    }


def _touchdowns(landed: list[dict]) -> dict:
    tds = [a["touchdown"] for a in landed if (a.get("touchdown") or {}).get("off_centreline_m") is not None]
    if not tds:
        return {}
    off = np.abs([td["off_centreline_m"] for td in tds])
    past = np.array([td["past_threshold_m"] for td in tds])
    return {"touchdowns": len(tds), "off_centreline_m_median": round(float(np.median(off)), 1),
            "off_centreline_m_max": round(float(np.max(off)), 1),
            "past_threshold_m_median": round(float(np.median(past)), 1),
            "past_threshold_m_range": [round(float(past.min()), 1), round(float(past.max()), 1)],
            "sink_fpm_median": float(np.median([td["sink_fpm"] for td in tds]))}


def pair_summary(results: list[dict]) -> dict:
    """Losses of separation counted per pair, not per agent: for each volume,
    how many pairs entered it by who flew them ("pattern-sorts"), and who
    had to give way by the right-of-way rules, by planner."""
    out: dict[str, dict] = {}
    for ep in results:
        kind = {a["id"]: a.get("planner", "?") for a in ep["agents"]}
        for p in ep.get("pairs", []):
            v = out.setdefault(p["volume"], {"pairs": 0, "by_pair": {}, "gives_way": {}, "rules": {}})
            v["pairs"] += 1
            key = "-".join(sorted((kind[p["a"]], kind[p["b"]])))
            v["by_pair"][key] = v["by_pair"].get(key, 0) + 1
            v["rules"][p["rule"]] = v["rules"].get(p["rule"], 0) + 1
            for ident in p["gives_way"]:
                v["gives_way"][kind[ident]] = v["gives_way"].get(kind[ident], 0) + 1
    return out


def now() -> float:
    return time.perf_counter()
