"""What the companion must know of its aircraft type (params/aircraft/*.toml):
the approach it hands over to the autopilot's AUTO landing, the go-around
it flies itself, and its performance: which primitives it can fly and how
it (with its autopilot) responds to new targets.

The SITL reads the same file for the flight model and the autopilot; the
keys read here are this module's, the rest are the SITL's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import units
from .config import Section, load_toml, params_path

DEFAULT_AIRCRAFT = params_path("aircraft", "c172p.toml")
FINAL_SPEED_MARGIN = units.kt_to_mps(10)   # established on the final: no faster than the approach speed + this
SHORT_RUNWAY_AIM = 0.25    # on a runway shorter than 4 x the aim distance, the touchdown is aimed this far along it


@dataclass(frozen=True)
class ApproachProfile:
    approach_speed: float      # m/s on final (the AUTO landing's)
    glide_slope: float         # rad
    aim_distance: float        # m past the threshold the touchdown is aimed at
    go_around_speed: float     # m/s, the climb-out speed of a missed approach
    go_around_height: float    # m AGL the climb-out reaches before a new pattern is planned
    go_around_climb: float     # m/s, the climb-out's climb rate
    base_extension: float = 0.0  # m this type extends the downwind before base (a wider, longer final)
    stabilised_height: float = 152.4  # m AGL: below it, established on the final or go around

    def aim_for(self, runway) -> float:
        """m past the threshold to aim the touchdown at on this runway: the
        file's aim point, or on a short runway a quarter of its length (a
        pilot aims closer in where the runway is short: at Palo Alto's 792 m
        the 300-m aim point left the c172p's roll no margin)."""
        return min(self.aim_distance, SHORT_RUNWAY_AIM * runway.length)

    @property
    def final_speed_cap(self) -> float:
        """m/s: established on the final (and low near it) no faster than
        this: the approach speed + 10 kt."""
        return self.approach_speed + FINAL_SPEED_MARGIN

    @staticmethod
    def from_section(la: Section) -> "ApproachProfile":
        """Read this profile's keys of a [landing] section (the caller owns
        the section and rejects the keys nobody read)."""
        kt = units.kt_to_mps
        return ApproachProfile(
            approach_speed=kt(la.number("approach_speed_kt", 65, min=20, max=200)),
            glide_slope=units.deg_to_rad(la.number("glide_slope_deg", 3.0, min=1.0, max=8.0)),
            aim_distance=la.number("aim_distance_m", 150, min=0, max=1000),
            go_around_speed=kt(la.number("go_around_speed_kt", 75, min=20, max=200)),
            go_around_height=units.ft_to_m(la.number("go_around_height_ft", 800, min=200, max=5000)),
            go_around_climb=units.fpm_to_mps(la.number("go_around_climb_fpm", 700, min=100, max=5000)),
            stabilised_height=units.ft_to_m(la.number("stabilised_by_ft", 500, min=0, max=3000)),
        )

    @staticmethod
    def load(path: str | Path = DEFAULT_AIRCRAFT) -> "ApproachProfile":
        cfg = load_toml(path)
        profile = ApproachProfile.from_section(cfg.section("landing"))
        pattern = cfg.section("pattern", required=False)
        return replace(profile, base_extension=pattern_extension(pattern))


DEFAULT_RESPONSE = "default"      # the [performance] table's own time constants


def response_for(autopilot: str) -> str:
    """The response the aircraft file holds for the type flown by this
    autopilot (`sitl`, `arduplane` or `arduplane:PATH`): [performance.NAME]
    for a firmware, the [performance] table's own for the SITL's autopilot."""
    name = autopilot.partition(":")[0]
    return DEFAULT_RESPONSE if name == "sitl" else name


@dataclass(frozen=True)
class Response:
    """How the aircraft, flown by its autopilot, takes up a primitive's new
    targets: first-order lags of the bank, the airspeed and the climb rate
    (time constants measured by `sitl primitive-fidelity --fit`)."""
    bank_tau_s: float
    speed_tau_s: float
    climb_tau_s: float
    substep_s: float = 0.25           # the rollouts' integration step


@dataclass(frozen=True)
class Performance:
    """What a planner may ask of the type: the climb it makes at each
    airspeed (interpolated), the descent, the slowest it may fly in a bank,
    and its response."""
    climb_speeds: tuple[float, ...]   # m/s (true)
    max_climbs: tuple[float, ...]     # m/s at those speeds
    max_descent: float                # m/s (positive)
    response: Response
    stall_speed: float = 0.0          # m/s true, wings level, 1 g (0: not declared)
    stall_margin: float = 1.2         # the slowest airspeed asked for, as a multiple of the stall speed
    landing_spacing_s: float = 0.0    # s behind the aircraft ahead's threshold crossing (0: not declared)
    landing_distance: float = 0.0     # m threshold to stop, calm, ISA sea level (0: not declared)
    measured_at: float = 0.0          # m MSL the stall speed (true) and the climbs were measured at
    service_ceiling: float = 0.0      # m MSL where the climb is gone (0: not declared: no derating)

    def at_altitude(self, alt_m: float) -> "Performance":
        """The same type flown at another height (a field's pattern altitude):
        its stall speed, constant in equivalent airspeed, is a faster true
        airspeed as the air thins; its best climb falls off linearly to the
        service ceiling (the excess power of a normally aspirated engine)."""
        if self.service_ceiling <= 0 or abs(alt_m - self.measured_at) < 1.0:
            return self
        tas = math.sqrt(units.isa_density_ratio(self.measured_at) / units.isa_density_ratio(alt_m))
        left = max(0.0, (self.service_ceiling - alt_m) / (self.service_ceiling - self.measured_at))
        return replace(self, max_climbs=tuple(c * left for c in self.max_climbs), stall_speed=self.stall_speed * tas,
                       measured_at=alt_m)

    def runway_needed(self, field_elevation: float) -> float:
        """The runway (m, threshold to far end) its landing needs at a field
        this high: the distance grows as the air thins (the touchdown's true
        airspeed, and so its energy, grows as 1/density)."""
        return self.landing_distance / units.isa_density_ratio(field_elevation)

    def max_climb(self, airspeed):
        return np.interp(airspeed, self.climb_speeds, self.max_climbs)

    def min_airspeed(self, bank):
        """The slowest airspeed asked for in a level turn at `bank` (rad): the
        stall speed grows with the load factor as 1/sqrt(cos bank)."""
        return self.stall_margin * self.stall_speed / np.sqrt(np.cos(np.abs(bank)))

    def can_fly(self, airspeed, climb_rate, bank=0.0, tolerance: float = 0.05):
        """Within the envelope (a little slack for the primitives' round
        numbers in climb; none in the stall margin)."""
        return ((climb_rate <= self.max_climb(airspeed) * (1 + tolerance) + 1e-9)
                & (-climb_rate <= self.max_descent * (1 + tolerance) + 1e-9)
                & (airspeed >= self.min_airspeed(bank) - 1e-9))

    @staticmethod
    def from_section(sec: Section, response: str = DEFAULT_RESPONSE) -> "Performance":
        """The [performance] table; its time constants are the response
        named `default`, a [performance.NAME] table holds another (the same
        type flown by another autopilot), and `response` picks one."""
        table = sec.get_list("max_climb_fpm_by_airspeed_kt", required=True)
        if (not isinstance(table, list) or len(table) < 1
                or not all(isinstance(r, list) and len(r) == 2 and all(isinstance(x, (int, float)) and not
                                                                      isinstance(x, bool) for x in r) for r in table)):
            raise sec.error("max_climb_fpm_by_airspeed_kt", f"expected [[kt, ft/min], ...], got {table!r}")
        table = sorted((float(k), float(f)) for k, f in table)
        if any(k <= 0 or f <= 0 for k, f in table):
            raise sec.error("max_climb_fpm_by_airspeed_kt", "airspeeds and climbs must be positive")
        responses = {DEFAULT_RESPONSE: _response(sec)}
        for name in sec.tables():
            if name == DEFAULT_RESPONSE:
                raise sec.error(name, f"'{DEFAULT_RESPONSE}' is the [performance] table's own response")
            one = sec.section(name)
            responses[name] = _response(one)
            one.done()
        if response not in responses:
            raise sec.error(response, f"no response of that name: this file has {', '.join(sorted(responses))} "
                                      f"(a [{sec.prefix}.{response}] table, from `sitl primitive-fidelity --fit`)")
        perf = Performance(tuple(units.kt_to_mps(k) for k, _ in table),
                           tuple(units.fpm_to_mps(f) for _, f in table),
                           units.fpm_to_mps(sec.number("max_descent_fpm", required=True, min=100, max=10000)),
                           responses[response],
                           units.kt_to_mps(sec.number("stall_speed_kt", 0.0, min=0, max=300)),
                           sec.number("stall_margin", 1.2, min=1.0, max=2.0),
                           sec.number("landing_spacing_s", 0.0, min=0, max=600),
                           units.ft_to_m(sec.number("landing_distance_ft", 0.0, min=0, max=20000)),
                           units.ft_to_m(sec.number("measured_at_ft", 0.0, min=-1500, max=30000)),
                           units.ft_to_m(sec.number("service_ceiling_ft", 0.0, min=0, max=60000)))
        sec.done()
        return perf

    @staticmethod
    def load(path: str | Path = DEFAULT_AIRCRAFT, response: str = DEFAULT_RESPONSE) -> "Performance":
        return Performance.from_section(load_toml(path).section("performance"), response)


def _response(sec: Section) -> Response:
    return Response(sec.number("bank_time_constant_s", required=True, min=0.0, max=10.0),
                    sec.number("speed_time_constant_s", required=True, min=0.0, max=300.0),
                    sec.number("climb_time_constant_s", required=True, min=0.0, max=30.0))


def pattern_extension(pattern: Section) -> float:
    """[pattern] base_extension_nm of an aircraft file, m."""
    return units.nm_to_m(pattern.number("base_extension_nm", 0.0, min=0, max=5))
