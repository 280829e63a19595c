"""TrajAir files at the data boundary (the format the TrajAir dataset and cmubig/sorts use).

A TrajAir scene file is space-separated text, no header, one row per
aircraft per second: `Frame ID x y z Headwind Crosswind`, with x, y, z in km
in the airport's runway frame (origin at the runway-08 threshold at KBTP)
and z the altitude MSL, wind in m/s. Reading checks every row and reports
the file and line of the first bad one; nothing is silently skipped.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import CompanionError
from .geo import RunwayFrame

COLUMNS = ("frame", "id", "x_km", "y_km", "z_km", "headwind_mps", "crosswind_mps")


class TrajAirError(CompanionError, ValueError):
    """A TrajAir file is missing, truncated or malformed."""


@dataclass(frozen=True)
class TrajAirTable:
    path: str
    frame: np.ndarray       # (R,) int seconds
    aircraft: np.ndarray    # (R,) int id
    xyz_km: np.ndarray      # (R, 3)
    wind: np.ndarray        # (R, 2) headwind, crosswind m/s

    def tracks(self) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per aircraft: (frames, xyz_km, wind) sorted by frame."""
        out = {}
        for ident in np.unique(self.aircraft):
            sel = self.aircraft == ident
            order = np.argsort(self.frame[sel], kind="stable")
            out[int(ident)] = (self.frame[sel][order], self.xyz_km[sel][order],
                               self.wind[sel][order])
        return out


def read_trajair_file(path: str | Path) -> TrajAirTable:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TrajAirError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajAirError(f"{path}: cannot read: {exc}") from None
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != len(COLUMNS):
            raise TrajAirError(f"{path}: line {lineno}: expected {len(COLUMNS)} columns "
                               f"({' '.join(COLUMNS)}), got {len(parts)}")
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise TrajAirError(f"{path}: line {lineno}: not a number in {line.strip()!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise TrajAirError(f"{path}: line {lineno}: non-finite value in {line.strip()!r}")
        if values[0] != int(values[0]) or values[1] != int(values[1]):
            raise TrajAirError(f"{path}: line {lineno}: Frame and ID must be integers")
        rows.append(values)
    if not rows:
        raise TrajAirError(f"{path}: no data rows")
    a = np.array(rows)
    return TrajAirTable(str(path), a[:, 0].astype(np.int64), a[:, 1].astype(np.int64),
                        a[:, 2:5], a[:, 5:7])


def trajair_files(folder: str | Path) -> list[Path]:
    folder = Path(folder)
    if not folder.is_dir():
        raise TrajAirError(f"{folder}: not a directory of TrajAir .txt files")
    files = sorted(folder.rglob("*.txt"))
    if not files:
        raise TrajAirError(f"{folder}: holds no .txt files")
    return files


def to_local_track(frame: RunwayFrame, xyz_km: np.ndarray) -> np.ndarray:
    """TrajAir km rows (K, 3) -> local (east, north, alt MSL) metres (K, 3)."""
    e, n, z = frame.to_local(xyz_km[:, 0], xyz_km[:, 1], xyz_km[:, 2])
    return np.stack([e, n, z], axis=-1)


def from_local_track(frame: RunwayFrame, points: np.ndarray) -> np.ndarray:
    x, y, z = frame.from_local(points[:, 0], points[:, 1], points[:, 2])
    return np.stack([x, y, z], axis=-1)


def reference_from_file(path: str | Path, frame: RunwayFrame, aircraft: int | None = None,
                        runway: str = ""):
    """A recorded TrajAir track as a reference path (local frame, speeds from
    its 1-Hz timing). `aircraft` picks one ID when the file holds several."""
    from .airspace.refpath import ReferencePath
    tracks = read_trajair_file(path).tracks()
    if aircraft is None:
        if len(tracks) != 1:
            raise TrajAirError(f"{path}: holds aircraft {sorted(tracks)}; say which one to use")
        aircraft = next(iter(tracks))
    if aircraft not in tracks:
        raise TrajAirError(f"{path}: no aircraft {aircraft} (it holds {sorted(tracks)})")
    frames, xyz, _ = tracks[aircraft]
    if len(frames) < 2 or np.any(np.diff(frames) <= 0):
        raise TrajAirError(f"{path}: aircraft {aircraft} needs >= 2 rows with increasing frames")
    return ReferencePath.from_track(to_local_track(frame, xyz), frames.astype(float), runway)


def wind_components(frame: RunwayFrame, wind_en) -> tuple[float, float]:
    """TrajAir's (Headwind, Crosswind) for a wind vector (the air's velocity,
    east/north m/s): the headwind for a landing along the frame's +x, and the
    crosswind from the right of +x (air moving toward +y). The public
    processing code does not document its sign convention; this is ours,
    and the reader uses the same one."""
    s, c = math.sin(frame.x_bearing_rad), math.cos(frame.x_bearing_rad)
    along = wind_en[0] * s + wind_en[1] * c
    left = -wind_en[0] * c + wind_en[1] * s
    return -along, left


@dataclass(frozen=True)
class Scene:
    """One TrajAir scene: contiguous 1-Hz frames, every aircraft's track."""
    path: str
    first_frame: int
    last_frame: int
    tracks: dict                     # id -> (frames, xyz_km, wind)


def split_scenes(table: TrajAirTable, max_gap_s: int = 1) -> list[Scene]:
    """Scenes at frame gaps (TrajAir starts a new scene when consecutive
    frames are more than 1 s apart)."""
    frames = np.unique(table.frame)
    breaks = np.nonzero(np.diff(frames) > max_gap_s)[0]
    starts = np.concatenate([[frames[0]], frames[breaks + 1]])
    ends = np.concatenate([frames[breaks], [frames[-1]]])
    scenes = []
    all_tracks = table.tracks()
    for lo, hi in zip(starts, ends, strict=True):
        tracks = {}
        for ident, (f, xyz, wind) in all_tracks.items():
            sel = (f >= lo) & (f <= hi)
            if sel.sum() >= 2:
                tracks[ident] = (f[sel], xyz[sel], wind[sel])
        if tracks:
            scenes.append(Scene(table.path, int(lo), int(hi), tracks))
    return scenes


def load_scenes(folder: str | Path) -> list[Scene]:
    """Every scene of every .txt file under a TrajAir folder."""
    return [s for f in trajair_files(folder) for s in split_scenes(read_trajair_file(f))]


def write_trajair_file(path: str | Path, rows: list[tuple]) -> None:
    """Rows (frame, id, x_km, y_km, z_km, headwind, crosswind), sorted by frame."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w") as fh:
        for fr, ident, x, y, z, hw, cw in sorted(rows, key=lambda r: (r[0], r[1])):
            fh.write(f"{int(fr)} {int(ident)} {x:.4f} {y:.4f} {z:.4f} {hw:.2f} {cw:.2f}\n")
