"""Continuous traffic at a non-towered field, flown by pattern pilots.

A scene keeps up to `max_aircraft` airborne: arrivals appear on a ring
around the airport (random bearing, height, clear of other traffic) and
departures take off from the runway in use when it is free. Wind is steady
or gusty (a mean plus an Ornstein-Uhlenbeck gust, the same for everyone);
the runway in use follows the mean wind. Every aircraft's track is
recorded at 1 Hz; the scene also counts losses of separation and NMACs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion import units
from companion.airspace.airport import Airport, PatternRules
from companion.airspace.arrivals import ring_arrival
from companion.autonomy.monitor import SeparationMonitor
from companion.geo import wind_vector
from companion.rules.separation import SeparationVolume
from companion.types import AircraftState

from sitl.traffic.controllers import RolloutController
from sitl.vehicle.kinematic import KinematicAircraft
from sitl.traffic.pilots import PatternPilot, PilotConfig, PilotStyle
from sitl.world import World
from sitl.world_runner import WorldRunner


@dataclass(frozen=True)
class SceneSpec:
    max_aircraft: int
    duration_s: float
    departure_fraction: float
    wind_from: float          # rad
    wind_speed: float         # m/s mean
    gust_std: float           # m/s; 0 = steady
    spawn_radius: tuple[float, float] = (8000.0, 10000.0)
    spawn_height: tuple[float, float] = (units.ft_to_m(1300), units.ft_to_m(2500))
    mean_spawn_interval_s: float = 90.0


@dataclass
class Flight:
    id: int
    kind: str                               # "arrival" | "departure"
    frames: list = field(default_factory=list)
    points: list = field(default_factory=list)
    end: str | None = None


@dataclass
class SceneResult:
    spec: SceneSpec
    runway: str
    flights: list[Flight]
    wind: np.ndarray                        # (T, 2) east/north wind at every second
    los: int = 0                            # pairs x seconds in loss of separation (0.2 km)
    nmac_events: int = 0                    # distinct NMAC encounters
    los_pairs: set = field(default_factory=set)
    go_arounds: int = 0


def run_scene(airport: Airport, rules: PatternRules, pilots: PilotConfig, spec: SceneSpec,
              rng: np.random.Generator, occupancy_s: float = 30.0,
              exit_distance: float = 12000.0) -> SceneResult:
    mean_wind = np.array(wind_vector(spec.wind_from, spec.wind_speed))
    runway = airport.active_runway(mean_wind)
    world = World(tuple(mean_wind), 1.0)
    gust = np.zeros(2)
    flights: dict[str, Flight] = {}
    pilots_by_id: dict[str, PatternPilot] = {}
    winds = []
    next_spawn = 0.0
    counter = 0
    los_vol = SeparationVolume("los", 200.0)
    nmac_vol = SeparationVolume("nmac", units.ft_to_m(500), units.ft_to_m(100))
    result = SceneResult(spec, runway.ident, [], np.zeros((0, 2)))
    separation = SeparationMonitor((los_vol, nmac_vol))
    runner = WorldRunner(world)              # no endpoints: nobody to wait for, as fast as it goes
    while world.time < spec.duration_s:
        # wind: the mean plus a gust that decorrelates over ~30 s
        if spec.gust_std > 0:
            gust += -gust / 30.0 + spec.gust_std * math.sqrt(2 / 30.0) * rng.standard_normal(2)
        world.wind_en = tuple(mean_wind + gust)
        winds.append(world.wind_en)
        airborne = [a for a in world.active() if a.airborne]
        if world.time >= next_spawn and len(airborne) < spec.max_aircraft:
            counter += 1
            made = _spawn(world, airport, rules, pilots, spec, rng, runway, counter, exit_distance)
            if made:
                ident, pilot, kind = made
                flights[ident] = Flight(counter, kind)
                pilots_by_id[ident] = pilot
            next_spawn = world.time + rng.exponential(spec.mean_spawn_interval_s)
        before = {a.id: a.state.position for a in world.active()}
        runner.step()
        t = int(round(world.time))
        now = world.active()
        for a in now:
            flights[a.id].frames.append(t)
            flights[a.id].points.append(a.state.position.tolist())
        up = [a for a in now if a.airborne]
        separation.start({a.id: before[a.id] for a in up})
        separation.update(world.time, {a.id: a.state.position for a in up})
        for a in up:
            f = flights[a.id]
            seg = np.stack([before[a.id], a.state.position])
            if f.kind == "arrival" and runway.gate_crossing(seg[None], rules.gate,
                                                             airport.field_elevation)[0]:
                a.airborne = False
                a.controller = RolloutController(runway, airport.field_elevation, world.time,
                                                 occupancy_s)
                f.end = "landed"
            elif math.hypot(a.state.east, a.state.north) > exit_distance + 2000.0:
                a.active = False
                f.end = "departed" if f.kind == "departure" else "left"
            elif a.state.alt < airport.field_elevation - 1.0:
                a.active = False
                f.end = "ground"
    for f in flights.values():
        f.end = f.end or "in flight"
    result.los = separation.pair_intervals[los_vol.name]
    result.los_pairs = separation.pairs.get(los_vol.name, set())
    result.nmac_events = separation.encounters[nmac_vol.name]
    result.flights = list(flights.values())
    result.wind = np.array(winds)
    result.go_arounds = sum(p.go_arounds for p in pilots_by_id.values())
    return result


def _spawn(world, airport, rules, pilots, spec, rng, runway, counter, exit_distance):
    style = PilotStyle.draw(rng, rules, pilots)
    ident = f"T{counter}"
    if rng.uniform() < spec.departure_fraction:
        if any(not a.airborne for a in world.active()) or _final_busy(world, runway):
            return None                                   # runway in use: wait
        e, n = runway.from_runway(0.0, 0.0)
        start = AircraftState(world.time, float(e), float(n), airport.field_elevation + 2.0,
                              runway.heading, style.rules.final_speed)
        exit_bearing = float(rng.uniform(0, 2 * math.pi))
        pilot = PatternPilot(ident, airport, style, pilots, start, runway, "departure",
                             exit_bearing=exit_bearing, exit_distance=exit_distance)
        kind = "departure"
    else:
        for _ in range(20):
            b = float(rng.uniform(0, 2 * math.pi))
            start = ring_arrival(airport, b, float(rng.uniform(*spec.spawn_radius)),
                                 float(rng.uniform(*spec.spawn_height)), style.rules.enroute_speed)
            start = AircraftState(world.time, start.east, start.north, start.alt, start.heading,
                                  start.airspeed)
            if all(math.hypot(a.state.east - start.east, a.state.north - start.north) > 3000.0
                   for a in world.active()):
                break
        else:
            return None
        pilot = PatternPilot(ident, airport, style, pilots, start, runway)
        kind = "arrival"
    world.add(ident, KinematicAircraft(start), pilot, runway.ident)
    return ident, pilot, kind


def _final_busy(world, runway) -> bool:
    """An arrival within a mile of the threshold on the approach side."""
    for a in world.active():
        u, v = runway.to_runway(a.state.east, a.state.north)
        if a.airborne and -1852.0 < u < 0 and abs(v) < 600:
            return True
    return False
