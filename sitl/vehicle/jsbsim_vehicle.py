"""A simulated aircraft of the JSBSim world: FDM + guided autopilot + ground
monitor. It is what sitl.world.World steps (`state`, `set_targets`, `step`)
and what a MAVLink endpoint commands (modes, targets, mission, arming)."""
from __future__ import annotations

import logging
from dataclasses import replace

from companion.airspace.airport import Airport
from companion.types import AircraftState, GuidedTargets
from companion.units import FT_M, tas_to_eas

from sitl.vehicle.aircraft_params import AircraftParams
from sitl.vehicle.autopilot import GuidedAutopilot
from sitl.vehicle.ground_contact import Crash, GroundMonitor
from sitl.vehicle.jsbsim_fdm import FdmSample, JSBSimFDM, Turbulence
from sitl.vehicle.sampled import SampledState

log = logging.getLogger(__name__)
NEAR_GROUND_M = 15.0          # below this the ground monitor checks every FDM step


class JSBSimVehicle(SampledState):
    kind = "jsbsim"

    def __init__(self, ident: str, params: AircraftParams, airport: Airport, seed: int,
                 turbulence: Turbulence = Turbulence()):
        self.id = ident
        self.params = params
        self.airport = airport
        self.fdm = JSBSimFDM(params, airport.frame, airport.field_elevation, seed, turbulence)
        self.autopilot: GuidedAutopilot | None = None
        self.monitor: GroundMonitor | None = None
        self.crash: Crash | None = None
        self._sample: FdmSample | None = None
        self._state: AircraftState | None = None
        self._steps = 0
        self._held_s = 0.0        # time held at rest, not flown by the FDM (its clock lags by this)

    def close(self) -> None:
        self.fdm.close()

    # -- starting -------------------------------------------------------------------
    def start_air(self, state: AircraftState, wind_en=(0.0, 0.0), mode: str = "GUIDED") -> None:
        """`state.airspeed` is taken as the calibrated airspeed to trim at."""
        self.fdm.start_air(state.east, state.north, state.alt, state.heading, state.airspeed, wind_en)
        self._begin(mode, on_ground=False)

    def start_runway(self, east: float, north: float, heading: float, wind_en=(0.0, 0.0)) -> None:
        self.fdm.start_runway(east, north, heading, wind_en)
        self._begin("LOITER", on_ground=True, armed=False)

    def _begin(self, mode: str, on_ground: bool, armed: bool = True) -> None:
        self._held_s = 0.0
        s = self.fdm.sample()
        fr = self.airport.frame
        home = (fr.lat0_deg, fr.lon0_deg, self.airport.field_elevation)
        self.autopilot = GuidedAutopilot(self.params, home, self.fdm.trim_controls(), s, mode, armed)
        self.monitor = GroundMonitor(self.params.crash, self.airport.runways, self.params.cg_height,
                                     on_ground)
        self._sample, self._state = s, None

    # -- world interface -----------------------------------------------------------
    # sample, state: SampledState

    def set_targets(self, targets: GuidedTargets | None) -> None:
        """Targets from an in-process controller; the airspeed is true, the
        autopilot holds calibrated (~equivalent) airspeed at this altitude."""
        if targets is not None and self.autopilot.mode == "GUIDED":
            eas = tas_to_eas(targets.airspeed, self.state.alt)
            self.autopilot.set_targets(replace(targets, airspeed=eas))

    @property
    def on_ground(self) -> bool:
        return bool(self._sample.wow)

    def step(self, dt: float, wind_en=(0.0, 0.0)) -> None:
        """Fly dt seconds: FDM steps at its rate, the autopilot every
        `autopilot_divider` of them. The ground monitor sees every step near
        the ground (below NEAR_GROUND_M); higher up, where only a sustained
        load factor can end the flight, it sees the load at every step and
        the full state at the autopilot's rate."""
        if self.crash is not None:            # a wreck stays where it came to rest
            return
        f, ap, mon = self.fdm, self.autopilot, self.monitor
        div = self.params.autopilot_divider
        n = max(1, round(dt / f.dt))
        if self.parked:
            self._hold_at_rest(n * f.dt)
            return
        f.set_wind(wind_en)
        for i in range(n):
            if self._steps % div == 0:
                f.set_controls(ap.update(self._sample, div * f.dt))
                f.lean(self._sample.alt)
            f.run()
            self._steps += 1
            near = f.agl_ft_node.get_double_value() * FT_M < NEAR_GROUND_M
            if near or self._steps % div == 0 or i == n - 1:
                s = self._read()
                self._sample = s
                east, north = ap.local(s) if near else (0.0, 0.0)
                crash = mon.update(s, east, north)
            else:
                crash = mon.update_load(f.nz_node.get_double_value(), f.time + self._held_s)
            if crash is not None:
                self._sample = self._read()
                self.crash = crash
                ap.armed = False
                log.warning("%s crashed at t=%.1f s: %s", self.id, crash.t, crash.reason)
                break
        self._state = None

    def _read(self) -> FdmSample:
        s = self.fdm.sample()
        return replace(s, t=s.t + self._held_s) if self._held_s else s

    @property
    def parked(self) -> bool:
        """Stopped and disarmed after a landing: held at rest, no longer flown.
        JSBSim's gear can rock a c172p standing with its brakes set in wind until
        the ground monitor judges a nose strike (seed 404, 5 agents, episode 94:
        stopped in a 10-kt wind, then pitch +2 to +9.5 deg every 3 s, then -14 deg).
        Armed again, it flies on from where it stood."""
        return self.landed and not self.autopilot.armed

    def _hold_at_rest(self, seconds: float) -> None:
        self._held_s += seconds
        self._sample = replace(self._sample, t=self._sample.t + seconds, vn=0.0, ve=0.0, vd=0.0,
                               p=0.0, q=0.0, r=0.0, yaw_rate=0.0, climb=0.0, groundspeed=0.0, nz=1.0)
        self._state = None

    @property
    def landed(self) -> bool:
        """Stopped on a runway after an AUTO landing."""
        return self.autopilot.landing_phase == "stopped" and self.crash is None
