"""A world aircraft flown by the ArduPlane SITL firmware: JSBSim physics with
the firmware's servo outputs, the firmware's MAVLink for the companion, and
the SITL's ground judge. It offers the world what sitl.vehicle.jsbsim_vehicle
offers (`state`, `sample`, `step`, `landed`, `crash`, `autopilot.mode`), so
the monitor, the records and the other aircraft see it like any other.

Start-up: the firmware boots for `boot_s` of its own time (GPS, EKF) while
the aircraft flies straight and level at its trim towards the scenario's
spawn point (a synthetic flight, what a ferry flight would have been); the
set-up arms it, sets home on the field and the scenario's mode; at the spawn
point the world's clock starts (t = 0) and JSBSim flies it from the same
state with the firmware's servos.

The c172p's controls as wired here: aileron, elevator, rudder and flaps by
the SERVOn_FUNCTIONs of the defaults files, throttle 0..1, the nose wheel
linked to the rudder as in the real aircraft, and the toe brakes worked by
the pilot's feet (ArduPlane has no wheel-brake output): on the wheels with
the throttle at idle, after a landing's touchdown, the rollout schedule of
sitl/vehicle/autopilot.py; full when disarmed on the ground.
"""
from __future__ import annotations

import logging
import math
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from companion.airspace.airport import Airport
from companion.types import AircraftState, GuidedTargets
from companion.units import G

from sitl.arduplane.firmware import ArduPlaneError, FirmwareProcess, Launch, free_instance, scratch_folder
from sitl.arduplane.gate import ClockGate
from sitl.arduplane.harness import Harness
from sitl.arduplane.physics import PhysicsLink, ServoMap, ned_from_home, state_message
from sitl.mavlink.adsb import AdsbConfig, AdsbReceiver, echo_icao, icao_for, report_of
from sitl.mavlink.endpoint import adsb_altitude
from companion.units import STANDARD_HPA
from sitl.vehicle.aircraft_params import AircraftParams, ArduPlaneSettings
from sitl.vehicle.autopilot import rollout_brake
from sitl.vehicle.ground_contact import Crash, GroundMonitor
from sitl.vehicle.jsbsim_fdm import Controls, FdmSample, JSBSimFDM, Turbulence
from sitl.vehicle.sampled import SampledState

import numpy as np

log = logging.getLogger(__name__)
NEAR_GROUND_M = 15.0
WATCHDOG_SCRIPT = "companion_watchdog.lua"     # its CWD_ parameters follow the scenario's watchdog_s
IDLE_THROTTLE = 0.05          # at or below: the pilot's feet may brake
_FPS = 0.3048


@dataclass
class FirmwareView:
    """What the SITL's records read of an aircraft's autopilot."""
    vehicle: "ArduPlaneVehicle"
    events: list = field(default_factory=list)

    @property
    def mode(self) -> str:
        return self.vehicle.harness.mode or "?"

    @property
    def armed(self) -> bool:
        return self.vehicle.harness.armed

    @property
    def landing_phase(self) -> str | None:
        return self.vehicle.landing_phase

    @property
    def nav(self):
        return self


class ArduPlaneVehicle(SampledState):
    kind = "arduplane"

    def __init__(self, ident: str, params: AircraftParams, airport: Airport, seed: int,
                 turbulence: Turbulence = Turbulence(), *, settings: ArduPlaneSettings, binary: Path,
                 companion_url: str | None, lockstep: bool, lockstep_timeout_s: float = 10.0,
                 connect_timeout_s: float = 30.0, adsb: AdsbConfig = AdsbConfig(), sysid: int = 1,
                 out_dir: Path | None = None, icao: int | None = None, watchdog_s: float | None = None):
        self.id = ident
        self.params = params
        self.airport = airport
        self.settings = settings
        self.fdm = JSBSimFDM(params, airport.frame, airport.field_elevation, seed, turbulence)
        self.servos = ServoMap.from_defaults(settings.defaults)
        self.monitor: GroundMonitor | None = None
        self.crash: Crash | None = None
        self.autopilot = FirmwareView(self)
        self.icao = icao or icao_for(ident)
        self.home = (airport.frame.lat0_deg, airport.frame.lon0_deg, airport.field_elevation)
        self.physics = PhysicsLink()
        self.gate = ClockGate(companion_url, lockstep, lockstep_timeout_s, connect_timeout_s) \
            if companion_url and lockstep else None
        self.harness: Harness | None = None
        self._adsb = AdsbReceiver(adsb, np.random.default_rng([seed, 246]))
        self._adsb_sent: dict[str, float] = {}
        self.companion_url = companion_url
        self.watchdog_s = watchdog_s          # the Lua watchdog's CWD_TIMEOUT (0: off), None: its own
        self._sysid = sysid
        self._binary = binary
        self._out_dir = out_dir
        self.process: FirmwareProcess | None = None
        self._sample: FdmSample | None = None
        self._state: AircraftState | None = None
        self._fw_t = 0.0                  # the firmware's clock (boot + world time)
        self._t0 = 0.0                    # firmware time at the world's t = 0
        self._touchdown_t: float | None = None
        self._touchdown_auto = False
        self._stopped = False
        self._held = False                # parked: stopped and disarmed, held at rest
        self.frame_wall_s = 0.0
        self._last_controls = Controls()
        # FDM steps per physics frame (the firmware's IMU rate is the frame rate, above its 50-Hz loop)
        self.steps = max(1, round(params.rate_hz / settings.physics_rate_hz))
        pm = self.fdm.fdm.get_property_manager()
        self._nodes = [pm.get_node(n) for n in _MESSAGE_PROPERTIES]
        self._nz = pm.get_node("accelerations/Nz")

    # -- the firmware ---------------------------------------------------------------------
    def _launch(self, mode: str, heading: float, arm: bool) -> None:
        st = self.settings
        serials = {1: None}
        # the aircraft's own address (its transponder's), and the watchdog as the scenario sets it
        setup = {"ADSB_ICAO_ID": float(self.icao)}
        if st.scripts and self.watchdog_s is not None and any(p.name == WATCHDOG_SCRIPT for p in st.scripts):
            setup.update({"CWD_ENABLE": 1.0, "CWD_TIMEOUT": self.watchdog_s} if self.watchdog_s > 0
                         else {"CWD_ENABLE": 0.0})
        self.harness = Harness(self._sysid, self.home, mode, st.heartbeat_within_s, st.ready_within_s, arm=arm,
                               params=setup)
        serials[1] = f"udpclient:127.0.0.1:{self.harness.port}"
        if self.gate is not None:
            serials[0] = f"udpclient:127.0.0.1:{self.gate.firmware_port}"
        elif self.companion_url:
            serials[0] = firmware_device(self.companion_url)
        else:
            serials[0] = "none"              # nobody flies it over MAVLink: no TCP port to wait on
        serials[2] = "tcp:3"                 # SERIAL2: a ground station's TCP port 5763 + 10 I, never waited for
        instance = free_instance()
        launch = Launch(self._binary, st.defaults, (*self.home, math.degrees(heading) % 360),
                        self.physics.port, serials, self._sysid, instance=instance)
        self.instance = instance
        folder = scratch_folder(self._out_dir, f"{self.id}-arduplane")
        if st.scripts:                       # the firmware runs the Lua scripts in its scripts/ folder
            (folder / "scripts").mkdir()
            for script in st.scripts:
                shutil.copyfile(script, folder / "scripts" / script.name)
        self.process = FirmwareProcess(launch, folder)

    def ground_station_port(self) -> int:
        """The TCP port of SERIAL2, for a ground station beside the companion."""
        return 5763 + 10 * self.instance

    def close(self) -> None:
        if self.process is not None:
            self.process.stop()
        for part in (self.harness, self.gate, self.physics):
            if part is not None:
                part.close()
        self.fdm.close()

    # -- starting -------------------------------------------------------------------------
    def start_air(self, state: AircraftState, wind_en=(0.0, 0.0), mode: str = "GUIDED") -> None:
        """Boot the firmware on a synthetic straight flight that reaches `state`
        when it is set up; JSBSim flies on from where that flight got to."""
        self.fdm.start_air(state.east, state.north, state.alt, state.heading, state.airspeed, wind_en)
        trim = self.fdm.sample()
        self._launch(mode, state.heading, arm=True)
        lat, lon, alt = self._boot(trim, moving=True)
        # the world's t = 0: JSBSim trimmed again exactly where the synthetic flight has got to
        e, n, _ = self.airport.frame.to_local(lat, lon, alt)
        self.fdm.start_air(float(e), float(n), alt, state.heading, state.airspeed, wind_en)
        self._begin(on_ground=False)

    def start_runway(self, east: float, north: float, heading: float, wind_en=(0.0, 0.0), mode: str = "MANUAL") -> None:
        self.fdm.start_runway(east, north, heading, wind_en)
        self._launch(mode, heading, arm=False)
        self._boot(self.fdm.sample(), moving=False)
        self.fdm.start_runway(east, north, heading, wind_en)
        self._begin(on_ground=True)

    def _begin(self, on_ground: bool) -> None:
        self._t0 = self._fw_t
        self.monitor = GroundMonitor(self.params.crash, self.airport.runways, self.params.cg_height, on_ground)
        self._sample, self._state = self._read(), None

    def _boot(self, trim: FdmSample, moving: bool) -> tuple[float, float, float]:
        """Frames until the set-up is done and `boot_s` has passed, on a
        synthetic flight that reaches the trim state then; the scenario's
        mode is set last (the firmware boots in MANUAL). In lockstep the
        firmware boots at real time until the companion is heard (as long
        as the connect timeout): its first heartbeat answers the firmware's,
        so it is there before GUIDED, and the firmware's watchdog never sees
        GUIDED without it. Returns where the synthetic flight ended."""
        st, h = self.settings, self.harness
        dt = self.steps * self.fdm.dt
        every = max(1, round(0.1 / dt))              # the set-up looked at ten times a second
        wall0 = time.monotonic()
        waiting = self.gate is not None               # for the companion's first heartbeat
        paced_from = (wall0, 0.0)
        frames = 0
        vel = (trim.vn, trim.ve, trim.vd) if moving else (0.0, 0.0, 0.0)
        accel = _level_accel(trim.roll, trim.pitch)
        ready_at = None
        while True:
            self._frame_in(first=frames == 0)
            frames += 1
            self._fw_t = frames * dt
            # the synthetic flight: where the trim state will be at the hand-over, minus what is left
            left = max(st.boot_s, ready_at or 0.0) - self._fw_t
            lat, lon = self._ahead(trim, vel, -left)
            alt = trim.alt + vel[2] * left
            self._answer(state_message(self._fw_t, (0.0, 0.0, 0.0), accel, ned_from_home(lat, lon, alt, self.home),
                                       (trim.roll, trim.pitch, trim.yaw), vel, trim.tas if moving else 0.0))
            if waiting:
                if self.gate.heartbeats or time.monotonic() - wall0 > self.gate.connect_timeout_s:
                    waiting = False
                    if not self.gate.heartbeats:
                        log.info("%s: no companion within %.0f s; booting on without it", self.id,
                                 self.gate.connect_timeout_s)
                else:
                    ahead = paced_from[0] + (self._fw_t - paced_from[1]) - time.monotonic()
                    if ahead > 0:
                        time.sleep(ahead)
            if frames % every:
                continue
            h.advance(self._fw_t)
            if h.step == "set" and ready_at is None:
                ready_at = self._fw_t
                log.info("%s: firmware set up at %.1f s (%.1f s wall)", self.id, ready_at, time.monotonic() - wall0)
            if h.step == "set" and not waiting and self._fw_t >= max(st.boot_s, ready_at) - 1e-9:
                h.enter_start_mode(self._fw_t)
            if h.ready:
                return lat, lon, alt
            if self._fw_t > st.ready_within_s + st.boot_s + self.gate_wait_s():
                raise ArduPlaneError(f"{self.id}: the ArduPlane SITL set-up did not finish "
                                     f"(stuck at {h.step})")

    def gate_wait_s(self) -> float:
        return self.gate.connect_timeout_s if self.gate is not None else 0.0

    def _ahead(self, trim: FdmSample, vel, seconds: float):
        """The trim position moved by the ground velocity for `seconds`."""
        from companion.geo import flat_displace
        return flat_displace(trim.lat, trim.lon, vel[1] * seconds, vel[0] * seconds)

    def _frame_in(self, first: bool = False):
        """The firmware's next servo frame (the gate's lockstep hold before it)."""
        st = self.settings
        timeout = st.first_frame_timeout_s if first else st.frame_timeout_s
        deadline = time.monotonic() + timeout
        while True:
            frame = self.physics.receive(0.05)
            if self.gate is not None:
                self.gate.poll()
            if frame is not None:
                return frame
            self.process.check()
            if time.monotonic() > deadline:
                raise ArduPlaneError(f"{self.id}: the ArduPlane SITL (pid {self.process.pid}) sent no servo "
                                     f"frame for {timeout:.0f} s: {self.process.last_words()}")

    def _answer(self, message: bytes) -> None:
        if self.gate is not None:
            self.gate.poll()
            self.gate.hold()
        self.physics.send(message)

    # -- the world's interface ---------------------------------------------------------------
    # sample, state: SampledState

    def set_targets(self, targets: GuidedTargets | None) -> None:
        """The firmware takes its targets from the companion over MAVLink only."""

    @property
    def on_ground(self) -> bool:
        return bool(self._sample.wow)

    @property
    def landed(self) -> bool:
        """Stopped on a runway after a touchdown in AUTO."""
        return self._stopped and self._touchdown_auto and self.crash is None

    @property
    def parked(self) -> bool:
        """Landed and disarmed by the firmware (LAND_DISARMDELAY after it
        judged the landing complete): held at rest from then on."""
        return self.landed and self._held

    @property
    def landing_phase(self) -> str | None:
        if self._stopped:
            return "stopped"
        if self._touchdown_t is not None and self.on_ground:
            return "rollout"
        if self.harness.mode == "AUTO" and not self.on_ground:
            return "approach"
        return None

    def hear(self, t: float, world) -> None:
        """The receiver hears the other aircraft; each new report goes to the firmware."""
        frame = self.airport.frame
        present = set()
        for ac in world.aircraft.values():
            own = ac.id == self.id
            if (own and not self._adsb.config.own_echo) or not ac.active or getattr(ac.fdm, "crash", None):
                continue
            present.add(ac.id)
            self._adsb.observe(t, ac.id, lambda fdm=ac.fdm: report_of(fdm, frame, world.wind_en))
        for ident, (heard_t, report) in self._adsb.table(t).items():
            if self._adsb_sent.get(ident) != heard_t and ident in present:
                self._adsb_sent[ident] = heard_t
                ac = world.aircraft[ident]
                icao = echo_icao(ident) if ident == self.id else (getattr(ac, "icao", None) or icao_for(ident))
                # on the firmware's own atmosphere (its SITL barometer knows no QNH) and GNSS datum
                kind, alt = adsb_altitude(report.alt, self._adsb.config.altitude, STANDARD_HPA, 0.0)
                self.harness.inject(icao, ident, report, kind, alt)
        for ident in [i for i in self._adsb_sent if i not in present]:
            self._adsb.forget(ident)
            del self._adsb_sent[ident]

    def step(self, dt: float, wind_en=(0.0, 0.0)) -> None:
        """`dt` of world time: a physics frame every `steps` FDM steps
        (the aircraft file's physics_rate_hz), each answered to the firmware."""
        if self.crash is not None:
            self._idle_frames(dt)
            return
        f, mon, steps = self.fdm, self.monitor, self.steps
        f.set_wind(wind_en)
        frame_dt = steps * f.dt
        wall0 = time.monotonic()
        fresh = False
        for _ in range(max(1, round(dt / frame_dt))):
            frame = self._frame_in()
            if self._held:
                self._fw_t += frame_dt
                self._answer(self._message(at_rest=True))
                continue
            f.set_controls(self._controls(frame.pwm))
            f.lean(self._sample.alt)          # the pilot's job: the firmware has no mixture
            for _ in range(steps):
                f.run()
            self._fw_t += frame_dt
            self._answer(self._message())
            # the ground judge sees every frame near the ground, the load factor everywhere
            if f.agl_ft_node.get_double_value() * _FPS < NEAR_GROUND_M:
                s = self._sample = self._read()
                fresh = True
                e, nn, _ = self.airport.frame.to_local(s.lat, s.lon, s.alt)
                crash = mon.update(s, float(e), float(nn))
                self._ground_phase(s)
            else:
                fresh = False
                crash = mon.update_load(self._nz.get_double_value(), self._fw_t - self._t0)
            if crash is not None:
                self.crash = crash
                log.warning("%s crashed at t=%.1f s: %s", self.id, crash.t, crash.reason)
                break
        if not fresh or self._held:
            self._sample = self._read() if not self._held else replace(self._sample, t=self._fw_t - self._t0)
        self.frame_wall_s += time.monotonic() - wall0
        if log.isEnabledFor(logging.DEBUG) and self._sample.wow:
            c, s = self._last_controls, self._sample
            log.debug("%s t=%.2f gs %.1f hdg %.1f r %.1f/s: ail %.2f elev %.2f rud %.2f thr %.2f brake %.2f",
                      self.id, s.t, s.groundspeed, math.degrees(s.yaw) % 360, math.degrees(s.r), c.aileron,
                      c.elevator, c.rudder, c.throttle, c.brake)
        self.harness.poll(self._fw_t - self._t0)
        self._state = None
        if self._stopped and not self.harness.armed:
            self._held = True

    def _idle_frames(self, dt: float) -> None:
        """A wreck: the firmware is still answered, at rest where it ended."""
        frame_dt = self.steps * self.fdm.dt
        for _ in range(max(1, round(dt / frame_dt))):
            self._frame_in()
            self._fw_t += frame_dt
            self._answer(self._message(at_rest=True))
        self.harness.poll(self._fw_t - self._t0)

    def _ground_phase(self, s: FdmSample) -> None:
        if s.wow_mains and self._touchdown_t is None and self.harness.mode == "AUTO":
            self._touchdown_t, self._touchdown_auto = s.t, True
        if not s.wow:
            if self._touchdown_t is not None and not self._stopped:
                self._touchdown_t = None            # bounced, or a touch-and-go
            return
        if self._touchdown_t is not None and s.groundspeed < self.params.landing.stopped_speed:
            if not self._stopped:
                self.autopilot.events.append((round(s.t, 1), "landing: stopped"))
            self._stopped = True

    # -- physics --------------------------------------------------------------------------------
    def _controls(self, pwm) -> Controls:
        m = self.servos
        c = m.controls(pwm)
        s = self._sample
        brake = 0.0
        if s.wow_mains and c.throttle <= IDLE_THROTTLE:
            if not self.harness.armed:
                brake = 1.0
            elif self._touchdown_t is not None:
                brake = rollout_brake(s.groundspeed, s.t - self._touchdown_t, self.params.landing.brake_delay_s)
        # the nose wheel follows the pedals (a positive rudder command yaws left, a positive steer right)
        self._last_controls = replace(c, brake=brake, steer=-c.rudder)
        return self._last_controls

    def _read(self) -> FdmSample:
        s = self.fdm.sample()
        return replace(s, t=self._fw_t - self._t0)

    def _message(self, at_rest: bool = False) -> bytes:
        """The state after this frame, read straight off the model's
        properties (every frame: no FdmSample built)."""
        (p, q, r, ax, ay, az, lat, lon, alt, roll, pitch, yaw, vn, ve, vd, vt) = \
            [node.get_double_value() for node in self._nodes]
        n, e, d = ned_from_home(lat, lon, alt, self.home)
        if at_rest or self._held:
            s = self._sample
            return state_message(self._fw_t, (0.0, 0.0, 0.0), _level_accel(s.roll, s.pitch), (n, e, d),
                                 (s.roll, s.pitch, s.yaw), (0.0, 0.0, 0.0), 0.0)
        return state_message(self._fw_t, (p, q, r), (ax * _FPS, ay * _FPS, az * _FPS), (n, e, d),
                             (roll, pitch, yaw), (vn * _FPS, ve * _FPS, vd * _FPS), vt * _FPS)


_MESSAGE_PROPERTIES = ("velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec",
                       "accelerations/a-pilot-x-ft_sec2", "accelerations/a-pilot-y-ft_sec2",
                       "accelerations/a-pilot-z-ft_sec2", "position/lat-geod-deg", "position/long-gc-deg",
                       "position/h-sl-meters", "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
                       "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
                       "velocities/vt-fps")


def _level_accel(roll: float, pitch: float) -> tuple[float, float, float]:
    """An accelerometer's reading in unaccelerated flight (or at rest)."""
    return (G * math.sin(pitch), -G * math.sin(roll) * math.cos(pitch), -G * math.cos(roll) * math.cos(pitch))


def firmware_device(url: str) -> str:
    """A companion URL as the firmware's own serial device string, for a
    companion that talks to the firmware directly (no lockstep)."""
    kind, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if kind == "udpout" and host and port.isdigit():
        return f"udpclient:{host}:{port}"
    if kind == "tcpin" and port.isdigit():
        return f"tcp:{port}"
    raise ArduPlaneError(f"endpoint {url!r}: the ArduPlane SITL serves a companion at udpout:HOST:PORT "
                         "(it sends there) or tcpin:HOST:PORT (it listens)")
