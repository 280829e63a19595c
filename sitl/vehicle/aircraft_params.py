"""The parameters of a simulated aircraft and its guided autopilot
(params/aircraft/*.toml), parsed into typed, validated objects."""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from companion import units
from companion.aircraft import DEFAULT_AIRCRAFT, ApproachProfile, Performance, pattern_extension
from companion.config import ConfigError, load_toml, resolve


@dataclass(frozen=True)
class Limits:
    airspeed_min: float        # m/s
    airspeed_max: float
    airspeed_cruise: float
    roll_limit: float          # rad
    max_climb: float           # m/s
    max_descent: float         # m/s (positive)
    loiter_radius: float       # m
    rtl_altitude_agl: float    # m


@dataclass(frozen=True)
class Landing:
    """How the autopilot flies the AUTO landing it is handed (the approach
    itself is the companion's ApproachProfile)."""
    flaps: float               # 0..1
    flap_speed: float          # m/s
    flare_height: float        # m, wheel height
    flare_pitch_rate: float    # rad/s the nose comes up in the flare
    flare_pitch: float         # rad, the flare attitude
    brake_delay_s: float
    stopped_speed: float       # m/s


@dataclass(frozen=True)
class CrashLimits:
    max_sink: float            # m/s at contact
    max_bank: float            # rad, on the ground
    min_pitch: float           # rad
    max_pitch: float
    max_load_g: float
    max_load_steps: int
    runway_margin: float       # m


@dataclass(frozen=True)
class Gains:
    heading_to_bank: float
    bank_kp: float
    bank_ki: float
    roll_damping: float
    yaw_damping: float
    climb_kp: float
    climb_ki: float
    pitch_kp: float
    pitch_ki: float
    pitch_damping: float
    speed_kp: float
    speed_ki: float
    climb_throttle: float
    altitude_capture: float
    speed_priority: float


@dataclass(frozen=True)
class ArduPlaneSettings:
    """How this type is flown by the ArduPlane SITL firmware (sitl.arduplane)."""
    defaults: tuple[Path, ...]     # its parameter files, layered in order
    boot_s: float                  # firmware s before the hand-over, the aircraft flown straight meanwhile
    heartbeat_within_s: float      # firmware s: no heartbeat by then is an error
    ready_within_s: float          # firmware s: the EKF ready and the set-up done by then
    frame_timeout_s: float         # wall s without a servo frame: the firmware has hung
    first_frame_timeout_s: float   # wall s for its first one (it starts up)
    physics_rate_hz: float = 60.0  # physics frames a second (the firmware's IMU rate), FDM steps grouped
    scripts: tuple[Path, ...] = () # Lua scripts copied into the firmware's scripts/ folder


@dataclass(frozen=True)
class AircraftParams:
    model: str
    rate_hz: int
    autopilot_rate_hz: int
    cg_height: float           # m
    limits: Limits
    approach: ApproachProfile
    landing: Landing
    crash: CrashLimits
    gains: Gains
    source: str
    arduplane: ArduPlaneSettings | None = None
    # the engine leaned for best power as pilots lean it: (altitude m MSL, mixture) points, full rich
    # below the first; () = always full rich
    mixture: tuple[tuple[float, float], ...] = ()

    def mixture_at(self, alt_m: float) -> float:
        """The mixture the schedule gives at an altitude (linear between its points)."""
        m = self.mixture
        if not m or alt_m <= m[0][0]:
            return 1.0
        for (a0, x0), (a1, x1) in zip(m, m[1:], strict=False):
            if alt_m <= a1:
                return round(x0 + (x1 - x0) * (alt_m - a0) / (a1 - a0), 3)
        return m[-1][1]

    @property
    def autopilot_divider(self) -> int:
        return max(1, round(self.rate_hz / self.autopilot_rate_hz))

    @staticmethod
    def load(path: str | Path = DEFAULT_AIRCRAFT) -> "AircraftParams":
        cfg = load_toml(path)
        f = cfg.section("fdm")
        model = f.string("model", "c172p")
        rate = f.integer("rate_hz", 120, min=30, max=1200)
        ap_rate = f.integer("autopilot_rate_hz", 40, min=20, max=rate)
        cg = units.ft_to_m(f.number("cg_height_ft", 4.36, min=0.0, max=20.0))
        mixture = _mixture_schedule(f)
        f.done()
        li = cfg.section("limits")
        kt, fpm = units.kt_to_mps, units.fpm_to_mps
        vmin = kt(li.number("airspeed_min_kt", required=True, min=20, max=300))
        vmax = kt(li.number("airspeed_max_kt", required=True, min=20, max=400))
        if vmax <= vmin:
            raise li.error("airspeed_max_kt", "must be above airspeed_min_kt")
        cruise = kt(li.number("airspeed_cruise_kt", required=True, min=20, max=400))
        if not vmin <= cruise <= vmax:
            raise li.error("airspeed_cruise_kt", "must lie within [airspeed_min_kt, airspeed_max_kt]")
        limits = Limits(vmin, vmax, cruise,
                        units.deg_to_rad(li.number("roll_limit_deg", 30, min=5, max=60)),
                        fpm(li.number("max_climb_fpm", 700, min=100, max=5000)),
                        fpm(li.number("max_descent_fpm", 1000, min=100, max=5000)),
                        li.number("loiter_radius_m", 500, min=50, max=5000),
                        units.ft_to_m(li.number("rtl_altitude_ft_agl", 1500, min=100, max=10000)))
        li.done()
        la = cfg.section("landing")
        approach = ApproachProfile.from_section(la)
        landing = Landing(la.number("flaps", 0.66, min=0.0, max=1.0),
                          kt(la.number("flap_speed_kt", 85, min=20, max=200)),
                          units.ft_to_m(la.number("flare_height_ft", 20, min=2, max=100)),
                          units.deg_to_rad(la.number("flare_pitch_rate_dps", 1.5, min=0.2, max=10)),
                          units.deg_to_rad(la.number("flare_pitch_deg", 5.0, min=0, max=15)),
                          la.number("brake_delay_s", 2.0, min=0.0, max=30.0),
                          kt(la.number("stopped_speed_kt", 1.0, min=0.1, max=10)))
        la.done()
        cr = cfg.section("crash")
        crash = CrashLimits(fpm(cr.number("max_sink_fpm", 900, min=100, max=5000)),
                            units.deg_to_rad(cr.number("max_bank_deg", 30, min=5, max=90)),
                            units.deg_to_rad(cr.number("min_pitch_deg", -12, min=-90, max=0)),
                            units.deg_to_rad(cr.number("max_pitch_deg", 18, min=0, max=90)),
                            cr.number("max_load_g", 6, min=2, max=50),
                            cr.integer("max_load_steps", 6, min=1, max=1000),
                            cr.number("runway_margin_m", 5, min=0, max=500))
        cr.done()
        g = cfg.section("gains")
        names = Gains.__dataclass_fields__
        gains = Gains(**{n: g.number(n, required=True) for n in names})
        g.done()
        Performance.from_section(cfg.section("performance"))   # the planner's, checked here too
        pt = cfg.section("pattern", required=False)
        approach = replace(approach, base_extension=pattern_extension(pt))
        pt.done()
        arduplane = _arduplane(cfg.section("arduplane", required=False), Path(path))
        cfg.done()
        return AircraftParams(model, rate, ap_rate, cg, limits, approach, landing, crash, gains, str(path),
                              arduplane, mixture)


def _mixture_schedule(f) -> tuple[tuple[float, float], ...]:
    """[fdm] best_power_mixture = [[ft MSL, mixture], ...], rising altitudes."""
    if not f.has("best_power_mixture"):
        return ()
    points = f.get_list("best_power_mixture")
    try:
        pts = [(float(a), float(x)) for a, x in points]
    except (TypeError, ValueError):
        raise f.error("best_power_mixture", f"expected [[altitude_ft, mixture], ...], got {points!r}") from None
    if any(not 0.3 <= x <= 1.0 for _, x in pts) or any(b[0] <= a[0] for a, b in zip(pts, pts[1:], strict=False)):
        raise f.error("best_power_mixture", f"expected rising altitudes and mixtures within 0.3..1, got {points!r}")
    return tuple((units.ft_to_m(a), x) for a, x in pts)


def _arduplane(a, path: Path) -> ArduPlaneSettings | None:
    if not a.keys():
        a.done()
        return None
    files = []
    for name in a.strings("defaults", required=True):
        f = resolve(path, name)
        if not f.is_file():
            raise ConfigError(f"{path}: key 'arduplane.defaults': {name!r}: no such file ({f})")
        files.append(f.resolve())
    if not files:
        raise a.error("defaults", "name at least one ArduPlane parameter file")
    scripts = []
    for name in a.strings("scripts", []):
        f = resolve(path, name)
        if not f.is_file() or f.suffix != ".lua":
            raise ConfigError(f"{path}: key 'arduplane.scripts': {name!r}: no such Lua script ({f})")
        scripts.append(f.resolve())
    out = ArduPlaneSettings(tuple(files), a.number("boot_s", 40.0, min=5.0, max=600.0),
                            a.number("heartbeat_within_s", 20.0, min=1.0, max=600.0),
                            a.number("ready_within_s", 120.0, min=5.0, max=1800.0),
                            a.number("frame_timeout_s", 10.0, min=0.5, max=600.0),
                            a.number("first_frame_timeout_s", 30.0, min=1.0, max=600.0),
                            a.number("physics_rate_hz", 60.0, min=50.0, max=1200.0), tuple(scripts))
    a.done()
    return out
