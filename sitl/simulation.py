"""The JSBSim SITL: a scenario's aircraft in one world, MAVLink endpoints for
those an outside companion flies, traffic flown in-process, logs on exit.

One tick (`dt` = 0.05 s of sim time): every endpoint is polled (commands in,
streams and ADS-B out), controllers decide, every FDM flies the tick at its
own rate with its autopilot. Once per sim second the trajectory and
separation are recorded and, in lockstep, the sim waits for one HEARTBEAT
from each companion (see docs/sitl.md, "Clock and lockstep").
"""
from __future__ import annotations

import csv
import json
import logging
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from companion import units
from companion.airspace.airport import DEFAULT_PATTERN_RULES, PatternRules
from companion.aircraft import ApproachProfile, Performance
from companion.autonomy.monitor import SeparationMonitor
from companion.sorts import DEFAULT_SORTS_PARAMS
from companion.trajair import wind_components, write_trajair_file
from companion.types import AircraftState

from sitl.arduplane.firmware import find_binary
from sitl.arduplane.vehicle import ArduPlaneVehicle
from sitl.clock import ClockConfig, Pacer
from sitl.traffic.controllers import ArduPlaneControlled, MavlinkControlled, TrafficController
from sitl.traffic.crowd import CrowdWatch, spawn_crowd
from sitl.mavlink.lockstep import LINGER_S, Lockstep
from sitl.experiments.config import DEFAULT_SELFPLAY, SelfPlayConfig
from sitl.traffic.pilots import DEFAULT_PILOTS
from sitl.vehicle.ground_contact import touchdown_summary
from sitl.vehicle.jsbsim_fdm import Turbulence
from sitl.mavlink.endpoint import EndpointConfig, VehicleEndpoint
from sitl.scenario import AircraftSpec, Scenario
from sitl.vehicle.jsbsim_vehicle import JSBSimVehicle
from sitl.world import World
from sitl.world_runner import WorldRunner

log = logging.getLogger(__name__)
TICK_S = 0.05


@dataclass
class Record:
    spec: AircraftSpec
    vehicle: JSBSimVehicle | ArduPlaneVehicle
    endpoint: VehicleEndpoint | None      # the SITL's own MAVLink endpoint (autopilot "sitl")
    controller: object
    rows: list = field(default_factory=list)
    left_at: float | None = None

    @property
    def firmware(self) -> ArduPlaneVehicle | None:
        """The aircraft flown by the ArduPlane SITL firmware."""
        return self.vehicle if isinstance(self.vehicle, ArduPlaneVehicle) else None


@dataclass(frozen=True, kw_only=True)
class SimulationFiles:
    """The files a simulation's traffic flies with and its separation is
    judged by (default: the shipped ones; `sitl run --params ...`)."""
    pattern_rules: Path = DEFAULT_PATTERN_RULES       # the FAA pattern the traffic flies
    planner_params: Path = DEFAULT_SORTS_PARAMS       # the in-process SoRTS traffic's planner
    pilots: Path = DEFAULT_PILOTS                     # the pattern pilots' styles
    selfplay: Path = DEFAULT_SELFPLAY                 # the LoS and NMAC volumes (self-play's metrics)


class Simulation:
    def __init__(self, scenario: Scenario, out_dir: str | Path | None, clock: ClockConfig = ClockConfig(),
                 tick_s: float = TICK_S, files: SimulationFiles = SimulationFiles()):
        self.scenario = scenario
        self.files = files
        self.rules = PatternRules.load(files.pattern_rules)    # the pattern every aircraft of it flies
        self.clock = clock
        self.out = Path(out_dir) if out_dir else None
        if self.out:
            self.out.mkdir(parents=True, exist_ok=True)
        ap = scenario.airport
        self.airport = ap
        self.runway = scenario.runway
        self.world = World(scenario.wind_en, tick_s)
        self.records: dict[str, Record] = {}
        self._vehicles: list = []
        self.epoch = time.time()
        self._planning = None
        self._pilots = None                   # the pattern pilots' styles, read for the first one
        self._stop = False
        self.ended_by: str | None = None      # duration | all done | stopped | error, once run
        self.lockstep: Lockstep | None = None
        metrics = SelfPlayConfig.load(files.selfplay)      # the experiment's LoS and NMAC volumes, one home
        self.separation = SeparationMonitor((metrics.los, metrics.nmac))
        self._los_name, self._nmac_name = metrics.los.name, metrics.nmac.name
        try:
            for k, spec in enumerate(scenario.aircraft):
                self._add(k, spec)
        except BaseException:
            self.close()                  # no firmware left running after a failed start
            raise
        self.crowd = spawn_crowd(self.world, scenario.crowd, self.runway.ident, scenario.seed)
        self.crowd_watch = CrowdWatch((metrics.los, metrics.nmac))

    # -- building ---------------------------------------------------------------------
    def _add(self, index: int, spec: AircraftSpec) -> None:
        sc, ap = self.scenario, self.airport
        turb = Turbulence.named(sc.turbulence, sc.wind_speed)
        seed = sc.seed * 1000 + index + 1
        if spec.autopilot == "arduplane":
            vehicle = ArduPlaneVehicle(
                spec.id, sc.aircraft_params, ap, seed, turb, settings=sc.aircraft_params.arduplane,
                binary=find_binary(spec.autopilot_path), companion_url=spec.url,
                lockstep=self.clock.lockstep and spec.lockstep, lockstep_timeout_s=self.clock.lockstep_timeout_s,
                connect_timeout_s=self.clock.connect_timeout_s, adsb=sc.adsb, sysid=spec.sysid, out_dir=self.out,
                icao=spec.icao, watchdog_s=sc.watchdog_s)
        else:
            vehicle = JSBSimVehicle(spec.id, sc.aircraft_params, ap, seed=seed, turbulence=turb)
        self._vehicles.append(vehicle)
        sp = spec.spawn
        if sp.on_runway is not None:
            rw = ap.runway(sp.on_runway)
            e, n = rw.from_runway(30.0, 0.0)
            vehicle.start_runway(float(e), float(n), rw.heading, sc.wind_en)
        else:
            e, n = sp.position()
            vehicle.start_air(AircraftState(0.0, e, n, sp.altitude, sp.heading, sp.airspeed),
                              sc.wind_en, mode=spec.mode if spec.controller == "mavlink" else "GUIDED")
        endpoint = None
        if spec.autopilot == "arduplane":
            controller = ArduPlaneControlled(vehicle)
        elif spec.controller == "mavlink":
            controller = MavlinkControlled()
            tlog = str(self.out / f"{spec.id}.tlog") if self.out else None
            endpoint = VehicleEndpoint(vehicle, self.world, spec.url, spec.sysid,
                                       EndpointConfig(sc.watchdog_s, sc.adsb, tlog, sc.signing_key, sc.firmware,
                                                      sc.mis_restart, sc.qnh_hpa, sc.geoid_m,
                                                      gps_loss=sc.gps_loss),
                                       seed=sc.seed * 1000 + index, epoch_unix_s=self.epoch,
                                       icao=spec.icao)
            endpoint.lockstep = self.clock.lockstep and spec.lockstep
        else:
            controller = TrafficController(self._inner_controller(index, spec, vehicle), vehicle,
                                           self.runway_of(spec), 1.0, 30.0)
        wa = self.world.add(spec.id, vehicle, controller, self.runway_of(spec).ident)
        wa.icao = spec.icao
        self.records[spec.id] = Record(spec, vehicle, endpoint, controller)

    def runway_of(self, spec: AircraftSpec):
        """The runway an aircraft lands on: its own, or the one the wind favours."""
        return self.airport.runway(spec.runway) if spec.runway else self.runway

    def _inner_controller(self, index: int, spec: AircraftSpec, vehicle: JSBSimVehicle):
        sc, ap = self.scenario, self.airport
        state = vehicle.state
        if spec.controller == "pattern":
            from sitl.traffic.pilots import PatternPilot, PilotConfig, PilotStyle
            rules = self.rules
            if self._pilots is None:
                self._pilots = PilotConfig.load(self.files.pilots)
            cfg = self._pilots
            style = PilotStyle.draw(np.random.default_rng([sc.seed, index, 7]), rules, cfg)
            style = style.with_base_extension(sc.aircraft_params.approach.base_extension)
            return PatternPilot(spec.id, ap, style, cfg, state, self.runway_of(spec),
                                entry="straight_in" if spec.entry == "straight_in" else "45")
        from companion.autonomy.flight import planner_flight
        from companion.autonomy.pilot import Landing
        from companion.sorts import load_planner_params, make_planner, PlanningContext
        from companion.app.costmap_cache import cached_costmap
        if self._planning is None:
            src, files = sc.aircraft_params.source, self.files
            # the type at this field's pattern altitude (its stall speed there, its climb)
            perf = Performance.load(src).at_altitude(ap.pattern_altitude)
            params = load_planner_params(files.planner_params).for_aircraft(perf, ApproachProfile.load(src))
            rules = self.rules
            # the map built once for this airport, pattern and map and kept (seconds at every start otherwise)
            self._planning = (params, PlanningContext(params, ap, rules, cached_costmap(ap, rules, params.costmap)))
        params, ctx = self._planning
        # the type's pattern (the downwind extended), also after a go-around
        return planner_flight(ctx, spec.id, make_planner("sorts", ctx), self.runway_of(spec), state,
                              rules=replace(ctx.rules, base_extension=sc.aircraft_params.approach.base_extension),
                              landing=Landing(ap, self.runway_of(spec), sc.aircraft_params.approach))

    # -- running ------------------------------------------------------------------------
    def endpoints(self) -> list[tuple[str, str, int]]:
        return [(r.spec.id, r.spec.url, r.spec.sysid) for r in self.records.values() if r.endpoint]

    def firmwares(self) -> list[tuple[str, ArduPlaneVehicle]]:
        return [(r.spec.id, r.firmware) for r in self.records.values() if r.firmware is not None]

    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        """Every firmware stopped, every model's scratch folder removed."""
        for v in self._vehicles:
            v.close()
        self._vehicles = []

    def done(self) -> bool:
        for r in self.records.values():
            v = r.vehicle
            if v.crash is not None or r.left_at is not None:
                continue
            # a companion's aircraft is done once its autopilot has disarmed it after the landing
            if (v.parked if r.spec.controller == "mavlink" else v.landed and r.controller.finished):
                continue
            return False
        return True

    def run(self, stop_when_done: bool = True, progress=None) -> dict:
        pacer = Pacer(self.clock.speedup)
        wall0 = time.monotonic()
        # a person's or ground station's aircraft is never waited for: it flies on in real sim time
        lockstep = Lockstep({r.spec.id: r.endpoint for r in self.records.values()
                             if r.endpoint and r.spec.lockstep},
                            self.clock.lockstep_timeout_s, self.clock.connect_timeout_s, lambda: self._stop)
        if self.clock.lockstep:
            lockstep.start(self.world.time)
            pacer.rebase(self.world.time)
        runner = WorldRunner(self.world, {r.spec.id: r.endpoint for r in self.records.values() if r.endpoint},
                             lockstep if self.clock.lockstep else None, pacer)
        self._record_second()
        done_at = None
        self.ended_by = "error"          # until the loop ends as it should
        self.lockstep = lockstep
        try:
            while not self._stop and self.world.time < self.scenario.duration_s - 1e-9:
                second = runner.step()
                for r in self.records.values():
                    wa = self.world.aircraft[r.spec.id]
                    if not wa.active and r.left_at is None:
                        r.left_at = self.world.time
                if second:
                    self._record_second()
                    if progress:
                        progress(self)
                    runner.barrier()
                    if stop_when_done and self.done():
                        # linger a few seconds: companions see the landing (stopped, disarmed)
                        done_at = self.world.time if done_at is None else done_at
                        if self.world.time >= done_at + LINGER_S - 1e-9:
                            self.ended_by = "all done"
                            break
                runner.pace()
            if self._stop:
                self.ended_by = "stopped"
            elif self.ended_by == "error":
                self.ended_by = "duration"
        finally:
            runner.poll()
            summary = self.summary(time.monotonic() - wall0)
            self.write_outputs(summary)
            for r in self.records.values():
                if r.endpoint is not None:
                    r.endpoint.close()
            self.close()
        return summary

    # -- records ------------------------------------------------------------------------
    def _record_second(self) -> None:
        t = int(round(self.world.time))
        live = []
        for r in self.records.values():
            wa = self.world.aircraft[r.spec.id]
            if not wa.active:
                continue
            v, s = r.vehicle, r.vehicle.sample
            st = v.state
            r.rows.append((t, r.spec.id, round(s.lat, 7), round(s.lon, 7), round(s.alt, 2),
                           round(st.east, 1), round(st.north, 1),
                           round(math.degrees(s.yaw) % 360, 1), round(s.cas, 2),
                           round(s.groundspeed, 2), round(s.climb, 2), v.autopilot.mode,
                           v.autopilot.landing_phase or "", int(s.wow)))
            if not s.wow and v.crash is None:
                live.append(r)
        positions = {r.spec.id: r.vehicle.state.position for r in live}
        self.separation.update(self.world.time, positions)
        if self.crowd:
            self.crowd_watch.update(positions, np.array([self.world.aircraft[c].state.position
                                                         for c in self.crowd]))

    def outcome(self, r: Record) -> str:
        v = r.vehicle
        if v.crash is not None:
            return "crashed"
        if v.landed:
            return "landed"
        if r.left_at is not None:
            return "left"
        return "on ground" if v.on_ground else "in flight"

    def summary(self, wall_s: float) -> dict:
        sc = self.scenario
        aircraft = []
        for r in self.records.values():
            v = r.vehicle
            ep = r.endpoint
            aircraft.append({
                "id": r.spec.id, "controller": r.spec.controller, "outcome": self.outcome(r),
                "mode": v.autopilot.mode, "touchdown": touchdown_summary(v.monitor.last_touchdown),
                "crash": None if v.crash is None else {"t": round(v.crash.t, 2), "reason": v.crash.reason},
                "los_s": self.separation.seconds[(r.spec.id, self._los_name)],
                "nmac_s": self.separation.seconds[(r.spec.id, self._nmac_name)],
                "min_separation_m": (None if self.separation.closest(r.spec.id) is None
                                     else round(self.separation.closest(r.spec.id), 1)),
                "crowd": self.crowd_watch.summary(r.spec.id) if self.crowd else None,
                "events": [[round(t, 1), e] for t, e in
                           list(v.autopilot.nav.events) + list(getattr(r.controller, "events", []))],
                "firmware": None if r.firmware is None else firmware_summary(r.firmware),
                "mavlink": None if ep is None else {
                    "url": r.spec.url, "sysid": r.spec.sysid, "received": ep.stats.received,
                    "sent": ep.stats.sent, "bad_frames": ep.stats.bad_frames,
                    "unknown_messages": ep.stats.unknown_messages,
                    "commands": ep.stats.commands, "results": ep.stats.results,
                    "watchdog_trips": ep.stats.watchdog_trips, "signing": ep.signing_counts(),
                    "lockstep_released": self.lockstep.released.get(r.spec.id, 0) if self.lockstep else 0,
                    "lockstep_rejoined": self.lockstep.rejoined.get(r.spec.id, 0) if self.lockstep else 0},
            })
        sim_s = self.world.time
        return {"scenario": sc.name, "source": sc.source, "seed": sc.seed, "pilots": str(self.files.pilots),
                "runway": self.runway.ident,
                "wind_from_deg": round(math.degrees(sc.wind_from) % 360, 1),
                "wind_kt": round(units.mps_to_kt(sc.wind_speed), 1), "turbulence": sc.turbulence,
                "clock": self.clock.describe(), "sim_s": round(sim_s, 2), "duration_s": sc.duration_s,
                "ended_by": self.ended_by, "wall_s": round(wall_s, 2), "crowd_aircraft": len(self.crowd),
                "realtime_factor": round(sim_s / wall_s, 1) if wall_s > 0 else None,
                "aircraft": aircraft}

    def write_outputs(self, summary: dict) -> None:
        if not self.out:
            return
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2))
        with (self.out / "trajectory.csv").open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", "id", "lat_deg", "lon_deg", "alt_m_msl", "east_m", "north_m",
                        "heading_deg", "cas_mps", "groundspeed_mps", "climb_mps", "mode",
                        "landing_phase", "on_ground"])
            rows = sorted((row for r in self.records.values() for row in r.rows),
                          key=lambda x: (x[0], x[1]))
            w.writerows(rows)
        frame = self.airport.trajair_frame
        hw, cw = wind_components(frame, self.scenario.wind_en)
        numbers = {ident: k + 1 for k, ident in enumerate(self.records)}
        traj = []
        for r in self.records.values():
            for row in r.rows:
                x, y, z = frame.from_local(row[5], row[6], row[4])
                traj.append((row[0], numbers[r.spec.id], float(x), float(y), float(z), hw, cw))
        write_trajair_file(self.out / "trajair" / f"{self.scenario.name}.txt", traj)
        from sitl.experiments.report import plot_tracks        # matplotlib only when writing outputs
        tracks = {r.spec.id: [(row[5], row[6]) for row in r.rows] for r in self.records.values()}
        notes = {a["id"]: a["outcome"] for a in summary["aircraft"]}
        plot_tracks(tracks, self.airport, self.out / "tracks.png",
                    f"{self.scenario.name}: runway {self.runway.ident}, wind "
                    f"{summary['wind_from_deg']:.0f}° at {summary['wind_kt']:.0f} kt, "
                    f"{summary['sim_s']:.0f} s", notes)


def firmware_summary(v: ArduPlaneVehicle) -> dict:
    """The ArduPlane SITL firmware's part of an aircraft's record."""
    g = v.gate
    return {"binary": str(v.process.launch.binary), "pid": v.process.pid, "instance": v.instance,
            "defaults": [str(p) for p in v.settings.defaults], "folder": str(v.process.folder),
            "ground_station": f"tcp:127.0.0.1:{v.ground_station_port()}",
            "physics_frames": v.physics.frames, "repeated_frames": v.physics.repeats,
            "adsb_injected": v.harness.injected, "mode": v.harness.mode, "armed": v.harness.armed,
            "lockstep": None if g is None else {"companion_heartbeats": g.heartbeats,
                                                "system_times": g.system_times, "released": g.released,
                                                "rejoined": g.rejoined, **g.datagrams},
            "statustext": [[t, text] for t, text in v.harness.events]}
