"""A crowded sky: many aircraft holding in orbits around the field, heard as
ADS-B by every receiver like any other aircraft (a scenario's `[crowd]`).

They are world aircraft (kinematic, so a hundred cost little), each flying
a constant-speed circle at its own altitude, its centre somewhere in the
ring `inner_nm`..`outer_nm` from the field: overflights and holds, not
pattern traffic. What the companion must show among them is that its
loop, its traffic table and its nearest-K picture hold up; how close each
scenario aircraft came to any of them is recorded (`CrowdWatch`) in the
3-D terms aviation uses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion import units
from companion.rules.separation import SeparationVolume
from companion.types import AircraftState, GuidedTargets
from sitl.vehicle.kinematic import KinematicAircraft

MAX_CROWD = 500            # aircraft: kinematic and cheap, but every receiver hears each once a second


@dataclass(frozen=True, kw_only=True)   # built from a file section: by name only
class CrowdConfig:
    aircraft: int = 0
    inner_nm: float = 3.0               # no orbit centre nearer the field than this ...
    outer_nm: float = 10.0              # ... or farther
    altitude_ft: tuple[float, float] = (4000.0, 8000.0)   # MSL: above the pattern and the arrivals
    orbit_radius_m: float = 1500.0
    airspeed_kt: float = 100.0


class OrbitController:
    """Holds a circle: the heading of the tangent, turned in by the radial
    error, at the bank the circle needs (plus margin to correct)."""
    finished = False              # it holds until the run ends

    def __init__(self, centre: tuple[float, float], radius: float, airspeed: float, altitude: float,
                 clockwise: bool):
        self.centre, self.radius, self.airspeed, self.altitude = centre, radius, airspeed, altitude
        self.sign = 1.0 if clockwise else -1.0
        self.lateral_accel = 1.5 * airspeed ** 2 / radius

    def update(self, t: float, own: AircraftState, view) -> GuidedTargets:
        de, dn = own.east - self.centre[0], own.north - self.centre[1]
        bearing_out = math.atan2(de, dn)
        error = (math.hypot(de, dn) - self.radius) / self.radius        # + outside the circle
        correction = max(-1.0, min(1.0, 2.0 * error)) * math.radians(45)
        heading = bearing_out + self.sign * (math.pi / 2 + correction)
        return GuidedTargets(self.airspeed, 2.5, self.altitude, heading % (2 * math.pi), self.lateral_accel)


def spawn_crowd(world, config: CrowdConfig, goal: str, seed: int) -> list[str]:
    """Add the crowd to `world` (ids C001, C002, ...; `goal` is only what
    an in-process planner's scene says they land on); returns their ids."""
    rng = np.random.default_rng([seed, 4242])
    ids = []
    v = units.kt_to_mps(config.airspeed_kt)
    lo, hi = (units.ft_to_m(a) for a in config.altitude_ft)
    for k in range(config.aircraft):
        d = units.nm_to_m(rng.uniform(config.inner_nm, config.outer_nm))
        b = rng.uniform(0, 2 * math.pi)
        centre = (d * math.sin(b), d * math.cos(b))
        phase = rng.uniform(0, 2 * math.pi)
        clockwise = bool(rng.integers(2))
        e = centre[0] + config.orbit_radius_m * math.sin(phase)
        n = centre[1] + config.orbit_radius_m * math.cos(phase)
        heading = (phase + (math.pi / 2 if clockwise else -math.pi / 2)) % (2 * math.pi)
        alt = float(rng.uniform(lo, hi))
        ident = f"C{k + 1:03d}"
        world.add(ident, KinematicAircraft(AircraftState(world.time, e, n, alt, heading, v)),
                  OrbitController(centre, config.orbit_radius_m, v, alt, clockwise), goal)
        ids.append(ident)
    return ids


class CrowdWatch:
    """Each second: every scenario aircraft against the whole crowd, the
    closest slant and horizontal distances and the seconds inside each 3-D
    volume (one array operation, not a pair loop over a hundred aircraft;
    a horizontal-only volume would count every overflight, so it is left out)."""

    def __init__(self, volumes: tuple[SeparationVolume, ...]):
        self.volumes = tuple(v for v in volumes if math.isfinite(v.vertical))
        self.closest_slant: dict[str, float] = {}
        self.closest_horizontal_within_500ft: dict[str, float] = {}
        self.seconds: dict[tuple[str, str], int] = {}

    def update(self, own: dict[str, np.ndarray], crowd: np.ndarray) -> None:
        if not len(crowd):
            return
        for ident, p in own.items():
            d = crowd - np.asarray(p, dtype=float)
            horizontal = np.hypot(d[:, 0], d[:, 1])
            vertical = np.abs(d[:, 2])
            slant = float(np.sqrt(horizontal ** 2 + vertical ** 2).min())
            self.closest_slant[ident] = min(self.closest_slant.get(ident, math.inf), slant)
            near = horizontal[vertical < units.ft_to_m(500)]
            if len(near):
                h = float(near.min())
                self.closest_horizontal_within_500ft[ident] = min(
                    self.closest_horizontal_within_500ft.get(ident, math.inf), h)
            for vol in self.volumes:
                inside = (horizontal < vol.horizontal) & (vertical < vol.vertical)
                if inside.any():
                    self.seconds[(ident, vol.name)] = self.seconds.get((ident, vol.name), 0) + 1

    def summary(self, ident: str) -> dict:
        def r(x):
            return None if x is None or math.isinf(x) else round(x, 1)
        return {"closest_slant_m": r(self.closest_slant.get(ident)),
                "closest_horizontal_within_500ft_m": r(self.closest_horizontal_within_500ft.get(ident)),
                **{f"{vol.name}_s": self.seconds.get((ident, vol.name), 0) for vol in self.volumes}}
