"""Cost map v(s): where aircraft usually fly (sorts.md §7, paper §Cost Map).

A normalised histogram over (wind class, height band, heading sector,
east cell, north cell), counted from trajectories: here the FAA reference
paths generated for arrivals from all bearings to every runway, plus any
TrajAir files given. The wind class is the runway in use (the reference
code keys on the sign of the wind's x component and, by a bug, always
looks up the same class, §11.1; we key on the runway the traffic lands on).
Headings come from each track's own consecutive points (the reference code
mixes rows of different aircraft, §11.10).

The leaf value of a joint state adds a keep-out penalty for flying low over
a runway other than aligned to land on it.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable

import numpy as np

from .. import units
from ..airspace.airport import Airport, PatternRules
from ..config import Section
from ..errors import CompanionError
from ..trajair import read_trajair_file, to_local_track, trajair_files
from ..types import AircraftState

FORMAT_VERSION = 1


class CostMapError(CompanionError, ValueError):
    """A cost-map file is missing, corrupt or made for another airport."""


@dataclass(frozen=True)
class CostMapParams:
    cell: float                  # m
    extent: float                # m, half-width of the square grid around the airport
    band: float                  # m height band
    max_height: float            # m AGL covered by the bands
    sectors: int
    count_clip: float
    blur_passes: int
    keepout_penalty: float
    keepout_margin: float        # m beyond each runway end
    keepout_halfwidth: float     # m either side of the centreline
    keepout_ceiling: float       # m AGL
    keepout_aligned: float       # rad: aligned within this to the landing runway -> no penalty
    arrival_bearing_step: float  # rad
    arrival_distances: tuple[float, ...]
    arrival_heights: tuple[float, ...]   # m AGL
    downwind_offsets: tuple[float, ...]  # m

    @staticmethod
    def from_section(sec: Section) -> "CostMapParams":
        p = CostMapParams(
            cell=sec.number("cell_m", required=True, min=10),
            extent=sec.number("extent_m", required=True, min=1000),
            band=units.ft_to_m(sec.number("height_band_ft", required=True, min=50)),
            max_height=units.ft_to_m(sec.number("max_height_ft_agl", required=True, min=500)),
            sectors=sec.integer("heading_sectors", required=True, min=1, max=72),
            count_clip=sec.number("count_clip", required=True, min=1),
            blur_passes=sec.integer("blur_passes", 1, min=0, max=10),
            keepout_penalty=sec.number("runway_keepout_penalty", required=True, min=0),
            keepout_margin=sec.number("keepout_margin_m", 300.0, min=0),
            keepout_halfwidth=sec.number("keepout_halfwidth_m", 500.0, min=0),
            keepout_ceiling=units.ft_to_m(sec.number("keepout_ceiling_ft_agl", 1200.0, min=0)),
            keepout_aligned=math.radians(sec.number("keepout_aligned_deg", 30.0, min=0, max=90)),
            arrival_bearing_step=math.radians(sec.number("arrival_bearing_step_deg", 15.0, min=1, max=180)),
            arrival_distances=sec.numbers("arrival_distances_m", required=True),
            arrival_heights=tuple(units.ft_to_m(h) for h in sec.numbers("arrival_heights_ft_agl", required=True)),
            downwind_offsets=tuple(units.nm_to_m(d) for d in sec.numbers("downwind_offsets_nm", required=True)),
        )
        sec.done()
        return p


class CostMap:
    def __init__(self, grid: np.ndarray, meta: dict, airport: Airport, params: CostMapParams):
        self.grid = grid.astype(np.float32)
        self.meta = meta
        self.airport = airport
        self.params = params
        self.cell = float(meta["cell_m"])
        self.extent = float(meta["extent_m"])
        self.band = float(meta["band_m"])
        self.sectors = int(meta["sectors"])
        self._flat = self.grid.ravel()
        self._shape = self.grid.shape       # (W, B, S, NX, NY)
        self._runway_u = [(r.threshold, r.along, r.length) for r in airport.runways]

    # -- building -------------------------------------------------------------
    @staticmethod
    def empty(airport: Airport, params: CostMapParams) -> "CostMap":
        n = int(math.ceil(2 * params.extent / params.cell))
        bands = int(math.ceil(params.max_height / params.band))
        grid = np.zeros((len(airport.runways), bands, params.sectors, n, n), np.float32)
        meta = {"format": FORMAT_VERSION, "airport": airport.icao,
                "runways": [r.ident for r in airport.runways], "cell_m": params.cell,
                "extent_m": params.extent, "band_m": params.band, "sectors": params.sectors,
                "sources": []}
        return CostMap(grid, meta, airport, params)

    def _indices(self, points: np.ndarray, headings: np.ndarray):
        """Flat grid indices (without the wind class) and an in-grid mask."""
        ix = np.floor((points[..., 0] + self.extent) / self.cell).astype(np.int64)
        iy = np.floor((points[..., 1] + self.extent) / self.cell).astype(np.int64)
        _, nb, ns, nx, ny = self._shape
        band = np.floor((points[..., 2] - self.airport.field_elevation) / self.band).astype(np.int64)
        band = np.clip(band, 0, nb - 1)
        width = 2 * math.pi / ns
        sector = np.floor(((headings % (2 * math.pi)) + width / 2) / width).astype(np.int64) % ns
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        idx = ((band * ns + sector) * nx + np.clip(ix, 0, nx - 1)) * ny + np.clip(iy, 0, ny - 1)
        return idx, inside

    def add_track(self, points: np.ndarray, runway_index: int) -> None:
        """Count one trajectory (K, 3) local metres, headings from its own
        consecutive points."""
        if len(points) < 2:
            return
        d = np.diff(points[:, :2], axis=0)
        moving = np.hypot(d[:, 0], d[:, 1]) > 1e-3
        hdg = np.arctan2(d[:, 0], d[:, 1])
        idx, inside = self._indices(points[1:][moving], hdg[moving])
        sel = idx[inside]
        per_class = self._flat.size // self._shape[0]
        np.add.at(self._flat, runway_index * per_class + sel, 1.0)

    def finish(self) -> None:
        """Clip counts, blur spatially and normalise log(1 + count) to [0, 1].

        The log keeps sparse arrival legs visible next to the pattern, where
        every arrival overlaps (the reference code normalises linearly, so a
        leg flown once is worth 1/200 of a pattern cell)."""
        g = np.log1p(np.minimum(self.grid, self.params.count_clip))
        for _ in range(self.params.blur_passes):      # [1 2 1]/4 along east, then north
            p = np.pad(g, [(0, 0)] * 3 + [(1, 1), (0, 0)])
            g = 0.25 * p[:, :, :, :-2] + 0.5 * p[:, :, :, 1:-1] + 0.25 * p[:, :, :, 2:]
            p = np.pad(g, [(0, 0)] * 4 + [(1, 1)])
            g = 0.25 * p[..., :-2] + 0.5 * p[..., 1:-1] + 0.25 * p[..., 2:]
        top = float(g.max())
        self.grid = (g / top if top > 0 else g).astype(np.float32)
        self._flat = self.grid.ravel()

    @staticmethod
    def build(airport: Airport, rules: PatternRules, params: CostMapParams,
              trajair: Iterable[str | Path] = ()) -> "CostMap":
        """From generated FAA pattern arrivals (all bearings, distances,
        heights, downwind offsets, to each runway) plus TrajAir folders."""
        folders = [(folder, trajair_files(folder)) for folder in trajair]   # a bad folder refused before the build
        cm = CostMap.empty(airport, params)
        bearings = np.arange(0.0, 2 * math.pi - 1e-9, params.arrival_bearing_step)
        n_paths = 0
        for ri, rw in enumerate(airport.runways):
            for offset in params.downwind_offsets:
                r = _with_offset(rules, offset)
                for dist in params.arrival_distances:
                    for h in params.arrival_heights:
                        for b in bearings:
                            e, n = dist * math.sin(b), dist * math.cos(b)
                            start = AircraftState(0.0, e, n, airport.field_elevation + h,
                                                  (b + math.pi) % (2 * math.pi), r.enroute_speed)
                            cm.add_track(airport.pattern_path(rw, start, r).points, ri)
                            n_paths += 1
        cm.meta["sources"].append(f"{n_paths} generated pattern arrivals")
        for folder, folder_files in folders:
            n_tracks = 0
            for f in folder_files:
                table = read_trajair_file(f)
                for _frames, xyz, wind in table.tracks().values():
                    pts = to_local_track(airport.trajair_frame, xyz)
                    for ri in _runway_classes(airport, wind):
                        cm.add_track(pts, ri)
                    n_tracks += 1
            cm.meta["sources"].append(f"{n_tracks} TrajAir tracks from {folder}")
        cm.finish()
        return cm

    # -- queries ---------------------------------------------------------------
    def value(self, points: np.ndarray, headings: np.ndarray, runway_index: int) -> np.ndarray:
        """Map value in [0, 1] at points (..., 3) flown on headings (...)."""
        idx, inside = self._indices(points, headings)
        per_class = self._flat.size // self._shape[0]
        return np.where(inside, self._flat[runway_index * per_class + idx], 0.0)

    def keepout(self, points: np.ndarray, headings: np.ndarray, runway_index: int) -> np.ndarray:
        """True where a point is low over a runway and not lined up to land
        on the runway in use."""
        p = self.params
        height = points[..., 2] - self.airport.field_elevation
        bad = np.zeros(points.shape[:-1], bool)
        for thr, along, length in self._runway_u:
            de, dn = points[..., 0] - thr[0], points[..., 1] - thr[1]
            u = de * along[0] + dn * along[1]
            v = -de * along[1] + dn * along[0]
            bad |= (u > -p.keepout_margin) & (u < length + p.keepout_margin) & \
                   (np.abs(v) < p.keepout_halfwidth)
        landing = self.airport.runways[runway_index].heading
        aligned = np.abs(np.angle(np.exp(1j * (headings - landing)))) < p.keepout_aligned
        return bad & (height < p.keepout_ceiling) & ~aligned

    def leaf_value(self, tracks: np.ndarray, headings: np.ndarray, runway_index: int) -> float:
        """v(s) of a joint state: mean over the agents' last tracks (P, T+1, 3)
        of map value minus the keep-out penalty, in [-penalty, 1]."""
        pts, hdg = tracks[:, 1:], headings[:, 1:]
        v = self.value(pts, hdg, runway_index)
        v = v - self.params.keepout_penalty * self.keepout(pts, hdg, runway_index)
        return float(v.mean())

    # -- files ------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        # float32, as built: a loaded map plans exactly as the one it was saved from
        with path.open("wb") as fh:
            np.savez_compressed(fh, grid=self.grid.astype(np.float32), meta=np.array(json.dumps(self.meta)))

    @staticmethod
    def load(path: str | Path, airport: Airport, params: CostMapParams) -> "CostMap":
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                stored = z["grid"]
                grid = (stored.astype(np.float32) / 65535.0 if stored.dtype == np.uint16   # older files
                        else stored.astype(np.float32))
                meta = json.loads(str(z["meta"]))
        except FileNotFoundError:
            raise CostMapError(f"{path}: cost map file not found "
                               "(build one with `companion costmap --out FILE`)") from None
        except Exception as exc:   # zip, npy, json and key errors: one clear message
            raise CostMapError(f"{path}: not a readable cost map ({type(exc).__name__}: {exc})") from None
        if meta.get("format") != FORMAT_VERSION:
            raise CostMapError(f"{path}: cost map format {meta.get('format')!r}, "
                               f"this version reads {FORMAT_VERSION}")
        if meta.get("airport") != airport.icao or meta.get("runways") != [r.ident for r in airport.runways]:
            raise CostMapError(f"{path}: made for {meta.get('airport')} runways {meta.get('runways')}, "
                               f"not {airport.icao} runways {[r.ident for r in airport.runways]}")
        if grid.ndim != 5 or grid.shape[0] != len(airport.runways) or grid.shape[2] != meta.get("sectors"):
            raise CostMapError(f"{path}: grid shape {grid.shape} does not match its metadata")
        return CostMap(grid, meta, airport, params)


def _with_offset(rules: PatternRules, offset: float) -> PatternRules:
    return replace(rules, downwind_offset=offset)


def _runway_classes(airport: Airport, wind: np.ndarray) -> list[int]:
    """Runway class of a recorded TrajAir track from its wind columns.

    TrajAir's 'Headwind' is taken as the headwind component for a landing
    along the frame's +x (toward the opposite threshold of its origin
    runway): positive selects the origin runway, negative the opposite one,
    calm (below the airport's calm speed) the calm-wind runway."""
    head = float(np.mean(wind[:, 0]))
    frame_rwy = next(r for r in airport.runways
                     if np.allclose(r.threshold, [airport.trajair_frame.origin_east_m,
                                                  airport.trajair_frame.origin_north_m]))
    if abs(head) < airport.calm_wind_speed:
        return [airport.runway_index(airport.calm_wind_runway)]
    if head > 0:
        return [airport.runways.index(frame_rwy)]
    return [i for i, r in enumerate(airport.runways)
            if abs(np.angle(np.exp(1j * (r.heading - frame_rwy.heading)))) > math.pi / 2]
