"""Self-play experiment configuration (params/selfplay.toml)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from companion import units
from companion.config import load_toml, params_path
from companion.rules.separation import SeparationVolume
from companion.rules.well_clear import TERMINAL

DEFAULT_SELFPLAY = params_path("selfplay.toml")
PILOTS = ("pattern", "pattern-avoid")      # rule-based pilots (the others are planners, companion.sorts)


@dataclass(frozen=True)
class SelfPlayConfig:
    spawn_radius: float
    min_bearing_separation: float
    spawn_height: tuple[float, float]     # m AGL
    spawn_airspeed: float
    wind_speed: tuple[float, float]       # m/s
    wind_from: float | None               # rad, None = random
    max_steps: int
    dt: float
    offtrack_radius: float
    los: SeparationVolume
    los_wide: SeparationVolume
    nmac: SeparationVolume
    wcv: SeparationVolume                 # well clear, DO-365's terminal-area values
    runway_occupancy_s: float
    source: str

    @staticmethod
    def load(path: str | Path = DEFAULT_SELFPLAY) -> "SelfPlayConfig":
        cfg = load_toml(path)
        sp, wd, ep, mt = (cfg.section(k) for k in ("spawn", "wind", "episode", "metrics"))
        lo, hi = sp.range("height_ft_agl", required=True, min=0)
        wlo, whi = wd.range("speed_kt", required=True, min=0)
        wfrom = wd.number("direction_deg_from", math.nan, min=0, max=360) if wd.has("direction_deg_from") else None
        c = SelfPlayConfig(
            spawn_radius=sp.number("radius_m", required=True, min=1000),
            min_bearing_separation=math.radians(sp.number("min_bearing_separation_deg", 30.0, min=0, max=180)),
            spawn_height=(units.ft_to_m(lo), units.ft_to_m(hi)),
            spawn_airspeed=units.kt_to_mps(sp.number("airspeed_kt", required=True, min=30)),
            wind_speed=(units.kt_to_mps(wlo), units.kt_to_mps(whi)),
            wind_from=math.radians(wfrom) if wfrom is not None else None,
            max_steps=ep.integer("max_steps", required=True, min=1),
            dt=ep.number("dt_s", 1.0, min=0.05, max=5.0),
            offtrack_radius=ep.number("offtrack_radius_m", required=True, min=1000),
            los=SeparationVolume("los", mt.number("los_horizontal_m", required=True, min=1)),
            los_wide=SeparationVolume("los_300m", mt.number("los_wide_horizontal_m", required=True, min=1)),
            nmac=SeparationVolume("nmac", units.ft_to_m(mt.number("nmac_horizontal_ft", required=True, min=1)),
                                  units.ft_to_m(mt.number("nmac_vertical_ft", required=True, min=1))),
            wcv=SeparationVolume("wcv", units.ft_to_m(mt.number("wcv_horizontal_ft", units.m_to_ft(TERMINAL.dmod), min=1)),
                                 units.ft_to_m(mt.number("wcv_vertical_ft", units.m_to_ft(TERMINAL.zthr), min=1))),
            runway_occupancy_s=mt.number("runway_occupancy_s", 30.0, min=0),
            source=str(path),
        )
        for s in (sp, wd, ep, mt, cfg):
            s.done()
        return c
