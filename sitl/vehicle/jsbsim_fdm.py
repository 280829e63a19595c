"""One JSBSim c172p flight-dynamics model: start, wind, turbulence, controls
in, SI state out. Nothing here decides anything; the autopilot flies it and
sitl.vehicle.ground_contact judges its contacts with the ground.

The facts about the jsbsim package this relies on: silence JSBSim before
the first FGFDMExec; trim in calm air, then add the wind by re-running the
initial conditions with the wind-shifted ground velocity (run_ic and trim
reset the wind); never re-write set-running on a running engine; geodetic,
not geocentric, latitude; every aircraft its own turbulence seed.
"""
from __future__ import annotations

import logging
import math
import shutil
import tempfile
import weakref
from dataclasses import dataclass

from companion import units
from companion.geo import LocalFrame

from sitl.vehicle.aircraft_params import AircraftParams

from ..errors import SitlError

log = logging.getLogger(__name__)
FPS = units.FT_M          # ft/s -> m/s

_jsbsim = None


def _import_jsbsim():
    """Import jsbsim once, silenced before the first FGFDMExec (it would print
    a banner and a 1300-line model dump otherwise)."""
    global _jsbsim
    if _jsbsim is None:
        import jsbsim
        jsbsim.FGJSBBase().debug_lvl = 0
        _jsbsim = jsbsim
    return _jsbsim


class FdmError(SitlError, RuntimeError):
    """The FDM could not be created or trimmed."""


@dataclass(frozen=True)
class Turbulence:
    """Milspec Dryden turbulence (JSBSim turb-type 3)."""
    severity: int = 0                 # 0 = none, 1..7
    wind_at_20ft: float = 0.0         # m/s, sets the intensity with severity

    @staticmethod
    def named(name: str, wind_speed: float) -> "Turbulence":
        levels = {"none": 0, "light": 2, "moderate": 4, "severe": 6}
        if name not in levels:
            raise ValueError(f"turbulence must be one of {', '.join(levels)}, got {name!r}")
        return Turbulence(levels[name], max(wind_speed, 2.5) if levels[name] else 0.0)


@dataclass(frozen=True)
class Controls:
    aileron: float = 0.0      # -1..1, JSBSim sign conventions
    elevator: float = 0.0     # -1..1, negative = nose up
    rudder: float = 0.0
    throttle: float = 0.0     # 0..1
    flaps: float = 0.0        # 0..1
    brake: float = 0.0        # 0..1 both wheels
    steer: float = 0.0        # -1..1 nose wheel


@dataclass(frozen=True)
class FdmSample:
    """The FDM's state in SI units (m, m/s, rad), one instant."""
    t: float
    lat: float                # deg geodetic
    lon: float                # deg
    alt: float                # m MSL of the CG
    agl: float                # m, CG above the terrain
    vn: float                 # m/s ground velocity, NED
    ve: float
    vd: float
    roll: float
    pitch: float
    yaw: float                # rad compass heading of the nose
    p: float
    q: float
    r: float
    yaw_rate: float           # rad/s heading rate
    cas: float                # m/s calibrated airspeed
    tas: float                # m/s true airspeed
    climb: float              # m/s, positive up
    groundspeed: float
    course: float             # rad, track over the ground
    beta: float               # rad sideslip
    throttle: float           # 0..1 position
    rpm: float
    nz: float                 # g, load factor
    wow: bool                 # any wheel on the ground
    wow_mains: bool           # both main wheels


class JSBSimFDM:
    kind = "jsbsim"

    def __init__(self, params: AircraftParams, frame: LocalFrame, field_elevation: float,
                 seed: int = 0, turbulence: Turbulence = Turbulence()):
        jsbsim = _import_jsbsim()
        self.params = params
        self.frame = frame
        self.field_elevation = field_elevation
        self._outdir = tempfile.mkdtemp(prefix="sitl-jsbsim-")
        # removed by close(), or when the model is collected or the process exits without it
        self._cleanup = weakref.finalize(self, shutil.rmtree, self._outdir, True)
        f = jsbsim.FGFDMExec(None)            # the package's own data root
        f.set_output_path(self._outdir)        # models that declare CSV output write there
        f.set_debug_level(0)
        if not f.load_model(params.model):
            raise FdmError(f"JSBSim has no aircraft model {params.model!r} "
                           f"(see {params.source}, key 'fdm.model')")
        f.disable_output()
        f.set_dt(1.0 / params.rate_hz)
        self.fdm = f
        self.dt = 1.0 / params.rate_hz
        self.seed = int(seed)
        self.turbulence = turbulence
        self.wind_en = (0.0, 0.0)
        self._last_controls: list[float | None] = [None] * len(_CONTROL_PROPERTIES)
        pm = f.get_property_manager()
        for name in _WRITTEN:                  # a misspelt property would be silently created
            if not pm.hasNode(name):
                raise FdmError(f"model {params.model!r} lacks property {name}")
        self.agl_ft_node = pm.get_node("position/h-agl-ft")   # read every step: cached
        self.nz_node = pm.get_node("accelerations/Nz")
        # property nodes, looked up once: a node reads in half the time of fdm[name]
        # and writes in a quarter, and a vehicle samples 40 times a simulated second
        self._control_nodes = [pm.get_node(n) for n in _CONTROL_PROPERTIES]
        self._sample_nodes = [pm.get_node(n) for n in _SAMPLED]
        self._mixture_node = pm.get_node("fcs/mixture-cmd-norm")
        self._mixture: float | None = None

    def close(self) -> None:
        """Remove the model's scratch output folder."""
        self._cleanup()

    # -- starting ------------------------------------------------------------
    def _initial(self, east, north, alt, heading, cas):
        f = self.fdm
        lat, lon, _ = self.frame.to_geodetic(east, north, alt)
        f["ic/lat-geod-deg"] = lat
        f["ic/long-gc-deg"] = lon
        f["ic/terrain-elevation-ft"] = units.m_to_ft(self.field_elevation)
        f["ic/psi-true-deg"] = math.degrees(heading) % 360.0
        f["ic/vc-kts"] = units.mps_to_kt(cas)
        f["ic/gamma-deg"] = 0.0
        return f

    def start_air(self, east: float, north: float, alt: float, heading: float, cas: float,
                  wind_en=(0.0, 0.0)) -> None:
        """Trimmed, wings-level flight at `cas` (calibrated m/s) and `alt` m MSL."""
        f = self._initial(east, north, alt, heading, cas)
        for name in _CONTROL_PROPERTIES:     # a new start inherits no controls or wind of a flight before
            f[name] = 0.0
        self._last_controls = [None] * len(_CONTROL_PROPERTIES)
        self.set_wind((0.0, 0.0))            # the trim is in still air; the wind is added after it
        f["ic/h-sl-ft"] = units.m_to_ft(alt)
        f.run_ic()
        self._note_fuel()
        f["propulsion/set-running"] = -1
        self._mixture = None
        self.lean(alt)
        try:
            f["simulation/do_simple_trim"] = 1
        except Exception as exc:                          # jsbsim.TrimFailureError
            raise FdmError(f"cannot trim the {self.params.model} at "
                           f"{units.mps_to_kt(cas):.0f} KCAS, {units.m_to_ft(alt):.0f} ft: {exc}") from None
        self._last_controls = [None] * len(_CONTROL_PROPERTIES)   # the trim wrote the commands behind our back
        self._add_wind_consistently(wind_en)
        self._apply_turbulence()

    def start_runway(self, east: float, north: float, heading: float, wind_en=(0.0, 0.0)) -> None:
        """At rest on its gear at field elevation, engine idling, brakes set."""
        f = self._initial(east, north, self.field_elevation, heading, 0.0)
        f["ic/h-agl-ft"] = 0.0
        f["ic/vc-kts"] = 0.0
        f.run_ic()
        self._note_fuel()
        f["propulsion/set-running"] = -1
        self._mixture = None
        self.lean(self.field_elevation)
        try:
            f["simulation/do_simple_trim"] = 2              # ground trim: gear not sunk in
        except Exception as exc:
            raise FdmError(f"cannot settle the {self.params.model} on the runway: {exc}") from None
        self._last_controls = [None] * len(_CONTROL_PROPERTIES)
        self.set_controls(Controls(throttle=0.0, brake=1.0))
        self.set_wind(wind_en)
        self._apply_turbulence()
        f.run()

    def refuel(self) -> None:
        """Every tank back to what it held at the start: a flight of hours
        (primitive after primitive on one firmware) never runs dry."""
        for name, lbs in zip(self._tanks(), self._fuel_lbs, strict=True):
            self.fdm[name] = lbs

    def _note_fuel(self) -> None:
        self._fuel_lbs = [self.fdm[name] for name in self._tanks()]

    def _tanks(self) -> list[str]:
        """The model's tank-contents properties, tank 0 first."""
        pm, names = self.fdm.get_property_manager(), []
        while pm.hasNode(f"propulsion/tank[{len(names)}]/contents-lbs"):
            names.append(f"propulsion/tank[{len(names)}]/contents-lbs")
        return names

    def _add_wind_consistently(self, wind_en) -> None:
        """Air-relative flight unchanged: ground velocity = air velocity + wind."""
        f = self.fdm
        we, wn = (float(w) / FPS for w in wind_en)
        if we == 0.0 and wn == 0.0:
            f.run()
            return
        vn, ve, vd = f["velocities/v-north-fps"], f["velocities/v-east-fps"], f["velocities/v-down-fps"]
        f["ic/vn-fps"], f["ic/ve-fps"], f["ic/vd-fps"] = vn + wn, ve + we, vd
        f["ic/theta-deg"] = f["attitude/theta-deg"]
        f["ic/phi-deg"] = f["attitude/phi-deg"]
        f["ic/psi-true-deg"] = f["attitude/psi-deg"]
        f.run_ic()                      # the engine keeps running: do not set-running again
        self.set_wind(wind_en)
        f.run()                         # derived values (vc, alpha) are stale until a step

    def _apply_turbulence(self) -> None:
        f = self.fdm
        f["simulation/randomseed"] = self.seed
        tb = self.turbulence
        f["atmosphere/turb-type"] = 3
        f["atmosphere/turbulence/milspec/severity"] = tb.severity
        f["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = tb.wind_at_20ft / FPS

    # -- running ---------------------------------------------------------------
    def set_wind(self, wind_en) -> None:
        """Steady wind, (east, north) m/s the air moves toward."""
        if tuple(wind_en) == self.wind_en:
            return
        self.wind_en = (float(wind_en[0]), float(wind_en[1]))
        self.fdm["atmosphere/wind-east-fps"] = self.wind_en[0] / FPS
        self.fdm["atmosphere/wind-north-fps"] = self.wind_en[1] / FPS

    def lean(self, alt_m: float) -> None:
        """The mixture for this altitude (the aircraft file's best-power schedule)."""
        m = self.params.mixture_at(alt_m)
        if m != self._mixture:
            self._mixture_node.set_double_value(m)
            self._mixture = m

    def set_controls(self, c: Controls) -> None:
        """Write the commands that changed."""
        last = self._last_controls
        for k, (node, value) in enumerate(zip(self._control_nodes, (c.aileron, c.elevator, c.rudder, c.throttle,
                                                                   c.flaps, c.brake, c.brake, c.steer),
                                              strict=True)):
            if last[k] != value:
                node.set_double_value(value)
                last[k] = value

    def trim_controls(self) -> Controls:
        """The commands the trim left (the autopilot's feed-forward). The trim's
        pitch-trim setting stays in place and adds to the elevator command."""
        f = self.fdm
        return Controls(f["fcs/aileron-cmd-norm"], f["fcs/elevator-cmd-norm"],
                        f["fcs/rudder-cmd-norm"], f["fcs/throttle-cmd-norm"])

    def run(self) -> None:
        self.fdm.run()

    @property
    def time(self) -> float:
        return self.fdm.get_sim_time()

    def sample(self) -> FdmSample:
        (lat, lon, alt, agl_ft, vn, ve, vd, phi, theta, psi, p, q, r, psidot, vc, vt, hdot, vg, psi_gt,
         beta, throttle, rpm, nz, wow, wow1, wow2) = (n.get_double_value() for n in self._sample_nodes)
        return FdmSample(
            self.fdm.get_sim_time(), lat, lon, alt, agl_ft * FPS, vn * FPS, ve * FPS, vd * FPS,
            phi, theta, psi, p, q, r, psidot, vc * FPS, vt * FPS, hdot * FPS, vg * FPS,
            psi_gt % (2 * math.pi), beta, throttle, rpm, nz, wow > 0.5, wow1 > 0.5 and wow2 > 0.5)


_SAMPLED = ("position/lat-geod-deg", "position/long-gc-deg", "position/h-sl-meters", "position/h-agl-ft",
            "velocities/v-north-fps", "velocities/v-east-fps", "velocities/v-down-fps",
            "attitude/phi-rad", "attitude/theta-rad", "attitude/psi-rad",
            "velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec", "velocities/psidot-rad_sec",
            "velocities/vc-fps", "velocities/vt-fps", "velocities/h-dot-fps", "velocities/vg-fps",
            "flight-path/psi-gt-rad", "aero/beta-rad", "fcs/throttle-pos-norm", "propulsion/engine/engine-rpm",
            "accelerations/Nz", "gear/wow", "gear/unit[1]/WOW", "gear/unit[2]/WOW")
_CONTROL_PROPERTIES = ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm",
                       "fcs/throttle-cmd-norm", "fcs/flap-cmd-norm", "fcs/left-brake-cmd-norm",
                       "fcs/right-brake-cmd-norm", "fcs/steer-cmd-norm")
_WRITTEN = ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm",
            "fcs/throttle-cmd-norm", "fcs/flap-cmd-norm", "fcs/left-brake-cmd-norm",
            "fcs/right-brake-cmd-norm", "fcs/steer-cmd-norm", "fcs/mixture-cmd-norm",
            "atmosphere/wind-north-fps", "atmosphere/wind-east-fps", "simulation/randomseed",
            "atmosphere/turb-type")
