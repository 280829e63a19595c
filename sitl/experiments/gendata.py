"""Synthetic TrajAir-format data: many mixed scenes flown by pattern pilots.

Each scene draws 1-6 aircraft at most, a share of departures, a wind from
either runway end (calm, steady or gusty) and a duration, runs the traffic
(sitl.traffic.scenes) and writes one TrajAir file: `Frame ID x y z Headwind
Crosswind`, 1 Hz, km in the airport's TrajAir frame. Scenes are split
train/val/test by scene, and a manifest records every scene.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion import units
from companion.airspace.airport import Airport, PatternRules
from companion.trajair import from_local_track, wind_components, write_trajair_file

from sitl.experiments.backends import map_jobs
from sitl.traffic.pilots import PilotConfig
from sitl.traffic.scenes import SceneSpec, run_scene

SPLITS = (("train", 0.8), ("val", 0.1), ("test", 0.1))


@dataclass(frozen=True, kw_only=True)
class GenSetup:
    """What every scene of a dataset shares."""
    airport: Airport
    rules: PatternRules
    pilots: PilotConfig
    out: Path


def draw_spec(rng: np.random.Generator, airport: Airport) -> SceneSpec:
    runway = airport.runways[int(rng.integers(len(airport.runways)))]
    calm = rng.uniform() < 0.25
    speed = 0.0 if calm else units.kt_to_mps(rng.uniform(3, 16))
    wind_from = (runway.heading + rng.uniform(-math.radians(60), math.radians(60))) % (2 * math.pi)
    gust = 0.0 if calm or rng.uniform() < 0.5 else units.kt_to_mps(rng.uniform(1, 4))
    return SceneSpec(max_aircraft=int(rng.integers(1, 7)),
                     duration_s=float(rng.uniform(1200, 3600)),
                     departure_fraction=float(rng.uniform(0.1, 0.45)),
                     wind_from=float(wind_from), wind_speed=float(speed), gust_std=float(gust))


def gen_scene(setup: GenSetup, seed: int, index: int, split: str) -> tuple[dict, list]:
    """One scene flown: its manifest entry and its TrajAir rows (written by
    the caller, so a scene flown on another machine lands here)."""
    rng = np.random.default_rng([seed, index])
    spec = draw_spec(rng, setup.airport)
    r = run_scene(setup.airport, setup.rules, setup.pilots, spec, rng)
    frame = setup.airport.trajair_frame
    rows = []
    for f in r.flights:
        if len(f.points) < 2:
            continue
        km = from_local_track(frame, np.array(f.points))
        for fr, (x, y, z) in zip(f.frames, km, strict=True):
            hw, cw = wind_components(frame, r.wind[min(fr - 1, len(r.wind) - 1)])
            rows.append((fr, f.id, x, y, z, hw, cw))
    name = f"{split}/scene_{index:05d}.txt"
    return {"file": name, "split": split, "index": index, "duration_s": spec.duration_s,
            "max_aircraft": spec.max_aircraft, "runway": r.runway,
            "wind_from_deg": round(math.degrees(spec.wind_from), 1),
            "wind_kt": round(units.mps_to_kt(spec.wind_speed), 1),
            "gust_kt": round(units.mps_to_kt(spec.gust_std), 1),
            "flights": len(r.flights), "rows": len(rows),
            "ends": {e: sum(1 for f in r.flights if f.end == e) for e in {f.end for f in r.flights}},
            "go_arounds": r.go_arounds, "los_pairs": len(r.los_pairs), "nmac_events": r.nmac_events}, rows


def plan_scenes(hours: float, seed: int, airport: Airport) -> list[tuple[int, str]]:
    """(index, split) for scenes whose durations add up to `hours`; the
    split is drawn per scene, seeded, so it does not depend on the order
    scenes are generated in."""
    total, index, plan = 0.0, 0, []
    while total < hours * 3600.0:
        spec = draw_spec(np.random.default_rng([seed, index]), airport)
        u = np.random.default_rng([seed, index, 7]).uniform()
        split = SPLITS[0][0] if u < SPLITS[0][1] else SPLITS[1][0] if u < SPLITS[0][1] + SPLITS[1][1] else SPLITS[2][0]
        plan.append((index, split))
        total += spec.duration_s
        index += 1
    return plan


def generate(setup: GenSetup, hours: float, seed: int, jobs: int = 1, progress=None,
             backend: str = "local", address: str | None = None) -> dict:
    plan = plan_scenes(hours, seed, setup.airport)
    work = [(seed, i, split) for i, split in plan]
    scenes = []
    for entry, rows in map_jobs(gen_scene, setup, work, jobs, progress, backend, address):
        write_trajair_file(setup.out / entry["file"], rows)
        scenes.append(entry)
    manifest = {"format": "TrajAir (Frame ID x y z Headwind Crosswind), 1 Hz, km in the "
                          f"{setup.airport.icao} runway frame (origin: runway-"
                          f"{_origin(setup.airport)} threshold)",
                "generator": "sitl gen-data (pattern pilots, kinematic world)",
                "airport": setup.airport.icao, "airport_file": str(Path(setup.airport.source).resolve()),
                "seed": seed, "hours_requested": hours,
                "hours": round(sum(s["duration_s"] for s in scenes) / 3600.0, 3),
                "splits": {name: sum(1 for s in scenes if s["split"] == name) for name, _ in SPLITS},
                "scenes": scenes}
    (setup.out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def _origin(airport: Airport) -> str:
    f = airport.trajair_frame
    return next(r.ident for r in airport.runways
                if np.allclose(r.threshold, [f.origin_east_m, f.origin_north_m]))
