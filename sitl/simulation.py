"""The JSBSim SITL: a scenario's aircraft in one world, MAVLink endpoints for
those an outside companion flies, traffic flown in-process, logs on exit.

One tick (`dt` = 0.05 s of sim time): every endpoint is polled (commands in,
streams and ADS-B out), controllers decide, every FDM flies the tick at its
own rate with its autopilot. Once per sim second the trajectory and
separation are recorded and, in lockstep, the sim waits for one HEARTBEAT
from each companion (see README, "Clock and lockstep").
"""
from __future__ import annotations

import csv
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from companion import units
from companion.airport import PatternRules, Runway
from companion.sorts.separation import violates
from companion.trajair import wind_components, write_trajair_file
from companion.types import AircraftState, GuidedTargets

from .autopilot import landing_mission
from .clock import ClockConfig, Pacer
from .experiment import SelfPlayConfig
from .ground_contact import touchdown_summary
from .jsbsim_fdm import Turbulence
from .mavlink_vehicle import EndpointConfig, VehicleEndpoint
from .scenario import AircraftSpec, Scenario
from .vehicle import JSBSimVehicle
from .world import World

log = logging.getLogger(__name__)
TICK_S = 0.05


def short_final(runway: Runway, state: AircraftState, field_elevation: float,
                glide_slope: float, aim_distance: float) -> bool:
    """Established on a short final, aligned and not far above the glide path
    to the aim point: where traffic hands over to the AUTO landing."""
    u, v = runway.to_runway(state.east, state.north)
    err = abs(math.remainder(state.heading - runway.heading, 2 * math.pi))
    glide_height = (aim_distance - u) * math.tan(glide_slope)
    height = state.alt - field_elevation
    return (-3000.0 < u < -200.0 and abs(v) < 150.0 and err < math.radians(25)
            and height < glide_height + units.ft_to_m(250))


class MavlinkControlled:
    """Targets come over MAVLink; the world asks nothing of this controller."""
    finished = False

    def update(self, t, own, view):
        return None


class TrafficController:
    """An in-process pilot (pattern pilot or planner) flying a JSBSim
    aircraft in GUIDED, asked every `period_s`; on a short final it hands
    over to the autopilot's AUTO landing, and after the stop it taxis clear
    (leaves the world) when the runway occupancy time is up."""

    # a planner's missed approach: over the runway, within this of the
    # centreline and this far below the go-around height, without a handover
    MISSED_LATERAL_M = 500.0
    MISSED_BELOW_GO_AROUND_M = units.ft_to_m(300)
    CLIMB_OUT_BANK = math.radians(10)      # heading corrections only, wings nearly level
    CLIMB_OUT_CAPTURE_M = 15.0             # this near the go-around height: the planner takes over

    def __init__(self, inner, vehicle: JSBSimVehicle, runway: Runway, period_s: float,
                 occupancy_s: float):
        self.inner = inner
        self.vehicle = vehicle
        self.runway = runway
        self.period_s = period_s
        self.occupancy_s = occupancy_s
        self.next_t = 0.0
        self.landing = False
        self.climbing_out = False      # a planner's missed approach, flown by this controller
        self.finished = False
        self.stopped_at: float | None = None
        self.events = getattr(inner, "events", [])

    def hand_over(self) -> None:
        """Land now, from wherever it is (self-play: the landing gate was crossed)."""
        if not self.landing:
            v = self.vehicle
            v.autopilot.set_mission(landing_mission(v.airport, self.runway, v.params.landing),
                                    current=2)
            v.autopilot.set_mode("AUTO", v.sample)
            self.landing = True

    def update(self, t: float, own: AircraftState, view) -> GuidedTargets | None:
        v = self.vehicle
        if self.landing:
            if v.landed and self.stopped_at is None:
                self.stopped_at = t
            if self.stopped_at is not None and t - self.stopped_at >= self.occupancy_s:
                self.finished = True
            return None
        if v.crash is not None:
            return None
        lp = v.params.landing
        if short_final(self.runway, own, v.airport.field_elevation, lp.glide_slope, lp.aim_distance):
            self.hand_over()
            self.events.append((t, "short final: AUTO landing"))
            return None
        if hasattr(self.inner, "go_around"):          # a pattern pilot flies its own
            if getattr(self.inner, "leg", None) == "rollout":
                # past the threshold without a handover: too high or not aligned
                self.inner.go_around(t, own, "not established for the landing")
        elif hasattr(self.inner, "missed_approach") and (self.climbing_out or
                                                         self._missed_approach(own)):
            return self._climb_out(t, own)
        if t + 1e-9 < self.next_t:
            return None
        self.next_t = t + self.period_s
        return self.inner.update(t, own, view)

    def _missed_approach(self, own: AircraftState) -> bool:
        """Over the runway, low, and not handed over: whatever the planner had
        in mind, this is no landing (it would fly on at treetop height)."""
        u, v = self.runway.to_runway(own.east, own.north)
        height = own.alt - self.vehicle.airport.field_elevation
        return 0.0 < u < self.runway.length and abs(v) < self.MISSED_LATERAL_M and \
            height < self.vehicle.params.landing.go_around_height - self.MISSED_BELOW_GO_AROUND_M

    def _climb_out(self, t: float, own: AircraftState) -> GuidedTargets | None:
        """A go-around as pilots fly it: climb straight out on the runway
        heading; at the go-around height the planner takes over with a new
        pattern from there."""
        lp = self.vehicle.params.landing
        target = self.vehicle.airport.field_elevation + lp.go_around_height
        if not self.climbing_out:
            self.climbing_out = True
            self.events.append((t, "missed approach: climbing out on the runway heading"))
        elif own.alt >= target - self.CLIMB_OUT_CAPTURE_M:
            self.climbing_out = False
            self.inner.missed_approach(self.vehicle.id)
            self.next_t = t
            return None
        limits = self.vehicle.params.limits
        return GuidedTargets(lp.go_around_speed, limits.max_climb, target, self.runway.heading,
                             units.G * math.tan(self.CLIMB_OUT_BANK))


@dataclass
class Record:
    spec: AircraftSpec
    vehicle: JSBSimVehicle
    endpoint: VehicleEndpoint | None
    controller: object
    rows: list = field(default_factory=list)
    left_at: float | None = None
    los: int = 0
    nmac: int = 0
    min_separation_m: float = math.inf


class Simulation:
    def __init__(self, scenario: Scenario, out_dir: str | Path | None, clock: ClockConfig = ClockConfig(),
                 tick_s: float = TICK_S):
        self.scenario = scenario
        self.clock = clock
        self.out = Path(out_dir) if out_dir else None
        if self.out:
            self.out.mkdir(parents=True, exist_ok=True)
        ap = scenario.airport
        self.airport = ap
        self.runway = scenario.runway
        self.world = World(scenario.wind_en, tick_s)
        self.records: dict[str, Record] = {}
        self.epoch = time.time()
        self._planning = None
        self._stop = False
        metrics = SelfPlayConfig.load()          # the experiment's LoS and NMAC volumes, one home
        self._los, self._nmac = metrics.los, metrics.nmac
        self._prev_positions: dict[str, np.ndarray] = {}
        self._lockstep_off: set[str] = set()
        for k, spec in enumerate(scenario.aircraft):
            self._add(k, spec)

    # -- building ---------------------------------------------------------------------
    def _add(self, index: int, spec: AircraftSpec) -> None:
        sc, ap = self.scenario, self.airport
        turb = Turbulence.named(sc.turbulence, sc.wind_speed)
        vehicle = JSBSimVehicle(spec.id, sc.aircraft_params, ap, seed=sc.seed * 1000 + index + 1,
                                turbulence=turb)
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
        if spec.controller == "mavlink":
            controller = MavlinkControlled()
            tlog = str(self.out / f"{spec.id}.tlog") if self.out else None
            endpoint = VehicleEndpoint(vehicle, self.world, spec.url, spec.sysid,
                                       EndpointConfig(sc.watchdog_s, sc.adsb, tlog),
                                       seed=sc.seed * 1000 + index, epoch_unix_s=self.epoch)
        else:
            controller = TrafficController(self._inner_controller(index, spec, vehicle), vehicle,
                                           self.runway, 1.0, 30.0)
        wa = self.world.add(spec.id, vehicle, controller, self.runway.ident)
        wa.icao = spec.icao
        self.records[spec.id] = Record(spec, vehicle, endpoint, controller)

    def _inner_controller(self, index: int, spec: AircraftSpec, vehicle: JSBSimVehicle):
        sc, ap = self.scenario, self.airport
        state = vehicle.state
        if spec.controller == "pattern":
            from .pilots import PatternPilot, PilotConfig, PilotStyle
            rules = PatternRules.load()
            cfg = PilotConfig.load()
            style = PilotStyle.draw(np.random.default_rng([sc.seed, index, 7]), rules, cfg)
            style = style.with_base_extension(sc.aircraft_params.pattern_base_extension)
            return PatternPilot(spec.id, ap, style, cfg, state, self.runway,
                                entry="straight_in" if spec.entry == "straight_in" else "45")
        from companion.sorts.planner import PlannerParams, PlanningContext, make_planner
        from .controllers import PlannerController
        if self._planning is None:
            params = PlannerParams.load()
            self._planning = (params, PlanningContext(params, ap, PatternRules.load()))
        params, ctx = self._planning
        ctx.set_reference_path(spec.id, ap.pattern_path(self.runway, state, ctx.rules))
        return PlannerController(make_planner("sorts", ctx), params.primitives, params.executor_lead)

    # -- running ------------------------------------------------------------------------
    def endpoints(self) -> list[tuple[str, str, int]]:
        return [(r.spec.id, r.spec.url, r.spec.sysid) for r in self.records.values() if r.endpoint]

    def stop(self) -> None:
        self._stop = True

    def done(self) -> bool:
        for r in self.records.values():
            v = r.vehicle
            if v.crash is not None or r.left_at is not None:
                continue
            if v.landed and (r.endpoint is not None or getattr(r.controller, "finished", False)):
                continue
            return False
        return True

    def poll_endpoints(self) -> None:
        for r in self.records.values():
            if r.endpoint is not None:
                r.endpoint.poll(self.world.time)

    def run(self, stop_when_done: bool = True, progress=None) -> dict:
        pacer = Pacer(self.clock.speedup)
        wall0 = time.monotonic()
        if self.clock.lockstep:
            self._wait_for_companions()
            pacer.rebase(self.world.time)
        self._record_second()
        next_second = 1.0
        try:
            while not self._stop and self.world.time < self.scenario.duration_s - 1e-9:
                self.poll_endpoints()
                self.world.step()
                for r in self.records.values():
                    wa = self.world.aircraft[r.spec.id]
                    if not wa.active and r.left_at is None:
                        r.left_at = self.world.time
                if self.world.time >= next_second - 1e-9:
                    next_second += 1.0
                    self._record_second()
                    if progress:
                        progress(self)
                    if self.clock.lockstep and self._barrier():
                        pacer.rebase(self.world.time)
                    if stop_when_done and self.done():
                        break
                pacer.wait(self.world.time)
        finally:
            self.poll_endpoints()
            summary = self.summary(time.monotonic() - wall0)
            self.write_outputs(summary)
            for r in self.records.values():
                if r.endpoint is not None:
                    r.endpoint.close()
        return summary

    # -- lockstep -------------------------------------------------------------------------
    def _lockstep_endpoints(self):
        return [r for r in self.records.values() if r.endpoint is not None
                and r.spec.id not in self._lockstep_off]

    def _wait_for_companions(self) -> None:
        deadline = time.monotonic() + self.clock.connect_timeout_s
        waiting = self._lockstep_endpoints()
        while waiting and time.monotonic() < deadline and not self._stop:
            self.poll_endpoints()
            waiting = [r for r in waiting if r.endpoint.companion_heartbeats == 0]
            time.sleep(0.002)
        for r in waiting:
            log.warning("lockstep: no companion heartbeat for %s within %.0f s; running it free",
                        r.spec.id, self.clock.connect_timeout_s)
            self._lockstep_off.add(r.spec.id)

    def _barrier(self) -> bool:
        """Send each lockstep companion this sim second (SYSTEM_TIME) and wait
        for its next HEARTBEAT; whatever it sent before that heartbeat (its
        commands for this second) is handled here, before the sim moves on.
        Heartbeats already waiting are drained first, so none is banked for
        a later second. True if the sim waited."""
        waited = False
        deadline = time.monotonic() + self.clock.lockstep_timeout_s
        for r in self._lockstep_endpoints():
            ep = r.endpoint
            ep.poll(self.world.time)
            seen = ep.companion_heartbeats
            ep.sync_time()
            while ep.companion_heartbeats <= seen:
                if time.monotonic() > deadline or self._stop:
                    log.warning("lockstep: companion of %s silent for %.0f s; running it free",
                                r.spec.id, self.clock.lockstep_timeout_s)
                    self._lockstep_off.add(r.spec.id)
                    break
                waited = True
                time.sleep(0.0002)
                ep.poll(self.world.time)
        return waited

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
        for i in range(len(live)):
            for j in range(i + 1, len(live)):
                a, b = live[i], live[j]
                pa, pb = positions[a.spec.id], positions[b.spec.id]
                d = float(np.hypot(*(pa[:2] - pb[:2])))
                for r in (a, b):
                    r.min_separation_m = min(r.min_separation_m, d)
                prev_a = self._prev_positions.get(a.spec.id, pa)
                prev_b = self._prev_positions.get(b.spec.id, pb)
                ta, tb = np.stack([prev_a, pa]), np.stack([prev_b, pb])
                if violates(ta, tb, self._los):
                    a.los += 1
                    b.los += 1
                if violates(ta, tb, self._nmac):
                    a.nmac += 1
                    b.nmac += 1
        self._prev_positions = positions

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
                "los_s": r.los, "nmac_s": r.nmac,
                "min_separation_m": None if math.isinf(r.min_separation_m) else round(r.min_separation_m, 1),
                "events": [[round(t, 1), e] for t, e in
                           list(v.autopilot.nav.events) + list(getattr(r.controller, "events", []))],
                "mavlink": None if ep is None else {
                    "url": r.spec.url, "sysid": r.spec.sysid, "received": ep.stats.received,
                    "sent": ep.stats.sent, "bad_frames": ep.stats.bad_frames,
                    "unknown_messages": ep.stats.unknown_messages,
                    "commands": ep.stats.commands, "results": ep.stats.results,
                    "watchdog_trips": ep.stats.watchdog_trips},
            })
        sim_s = self.world.time
        return {"scenario": sc.name, "source": sc.source, "seed": sc.seed, "runway": self.runway.ident,
                "wind_from_deg": round(math.degrees(sc.wind_from) % 360, 1),
                "wind_kt": round(units.mps_to_kt(sc.wind_speed), 1), "turbulence": sc.turbulence,
                "clock": self.clock.describe(), "sim_s": round(sim_s, 2), "wall_s": round(wall_s, 2),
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
        from .report import plot_tracks        # matplotlib only when writing outputs
        tracks = {r.spec.id: [(row[5], row[6]) for row in r.rows] for r in self.records.values()}
        notes = {a["id"]: a["outcome"] for a in summary["aircraft"]}
        plot_tracks(tracks, self.airport, self.out / "tracks.png",
                    f"{self.scenario.name}: runway {self.runway.ident}, wind "
                    f"{summary['wind_from_deg']:.0f}° at {summary['wind_kt']:.0f} kt, "
                    f"{summary['sim_s']:.0f} s", notes)
