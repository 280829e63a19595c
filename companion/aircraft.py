"""What the companion must know of its aircraft type (params/aircraft/*.toml):
the approach it hands over to the autopilot's AUTO landing, and the
go-around it flies itself.

The SITL reads the same file for the flight model and the autopilot; the
keys read here are this module's, the rest are the SITL's.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from . import units
from .config import Section, load_toml, params_path

DEFAULT_AIRCRAFT = params_path("aircraft", "c172p.toml")


@dataclass(frozen=True)
class ApproachProfile:
    approach_speed: float      # m/s on final (the AUTO landing's)
    glide_slope: float         # rad
    aim_distance: float        # m past the threshold the touchdown is aimed at
    go_around_speed: float     # m/s, the climb-out speed of a missed approach
    go_around_height: float    # m AGL the climb-out reaches before a new pattern is planned
    go_around_climb: float     # m/s, the climb-out's climb rate
    base_extension: float = 0.0  # m this type extends the downwind before base (a wider, longer final)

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
        )

    @staticmethod
    def load(path: str | Path = DEFAULT_AIRCRAFT) -> "ApproachProfile":
        cfg = load_toml(path)
        profile = ApproachProfile.from_section(cfg.section("landing"))
        pattern = cfg.section("pattern", required=False)
        return replace(profile, base_extension=pattern_extension(pattern))


def pattern_extension(pattern: Section) -> float:
    """[pattern] base_extension_nm of an aircraft file, m."""
    return units.nm_to_m(pattern.number("base_extension_nm", 0.0, min=0, max=5))
