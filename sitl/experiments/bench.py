"""`sitl bench`: how much faster than real time the JSBSim world runs.

Two figures per aircraft count, on one core: the whole SITL (FDMs at 120 Hz,
autopilots at 40 Hz, pattern-pilot traffic, one MAVLink endpoint streaming
and sending ADS-B, 1-Hz records) and the vehicles alone (FDM + autopilot).
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

from companion import units
from companion.link.mavlink import free_udp_port
from companion.types import AircraftState

from sitl.clock import ClockConfig
from sitl.scenario import AircraftSpec, Spawn, load_scenario
from sitl.simulation import Simulation
from sitl.vehicle.jsbsim_vehicle import JSBSimVehicle


def bench_scenario(n: int, sim_seconds: float):
    base = load_scenario()
    specs = []
    for k in range(n):
        b = math.radians(70 + 360.0 * k / n)
        spawn = Spawn(None, b, units.nm_to_m(5), base.airport.field_elevation + units.ft_to_m(2000 + 150 * k),
                      (b + math.pi) % (2 * math.pi), units.kt_to_mps(90))
        if k == 0:
            specs.append(AircraftSpec("OWN", "mavlink", spawn, f"udpout:127.0.0.1:{free_udp_port()}"))
        else:
            specs.append(AircraftSpec(f"T{k}", "pattern", spawn))
    return replace(base, name=f"bench-{n}", aircraft=tuple(specs), duration_s=sim_seconds)


def _vehicles_only(n: int, sim_seconds: float) -> float:
    sc = load_scenario()
    vehicles = []
    for k in range(n):
        v = JSBSimVehicle(f"V{k}", sc.aircraft_params, sc.airport, seed=k + 1)
        b = 2 * math.pi * k / max(n, 1)
        v.start_air(AircraftState(0, 6000 * math.sin(b), 6000 * math.cos(b),
                                  sc.airport.field_elevation + 600, b, units.kt_to_mps(90)))
        vehicles.append(v)
    t0 = time.perf_counter()
    for _ in range(int(sim_seconds / 0.05)):
        for v in vehicles:
            v.step(0.05)
    return sim_seconds / (time.perf_counter() - t0)


def bench(counts: list[int], sim_seconds: float = 300.0) -> dict:
    out = {"sim_seconds": sim_seconds, "fdm_rate_hz": None, "autopilot_rate_hz": None, "runs": []}
    for n in counts:
        sim = Simulation(bench_scenario(n, sim_seconds), None, ClockConfig(speedup=None))
        out["fdm_rate_hz"] = sim.scenario.aircraft_params.rate_hz
        out["autopilot_rate_hz"] = sim.scenario.aircraft_params.autopilot_rate_hz
        t0 = time.perf_counter()
        summary = sim.run(stop_when_done=False)
        wall = time.perf_counter() - t0
        out["runs"].append({"aircraft": n, "sitl_realtime_factor": round(summary["sim_s"] / wall, 1),
                            "vehicles_only_realtime_factor": round(_vehicles_only(n, min(sim_seconds, 120.0)), 1),
                            "wall_s": round(wall, 2)})
    return out
