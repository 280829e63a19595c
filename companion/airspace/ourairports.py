"""Airport files from OurAirports' public-domain data (runways.csv and,
optionally, airports.csv: https://ourairports.com/data/, mirrored in the
repository davidmegginson/ourairports-data).

A runway row holds both ends of one strip: the low-numbered end (le_*) and
the high-numbered one (he_*), each with its coordinates, elevation, true
heading and displaced threshold. Each end becomes one landing direction
of the airport file, its threshold moved down the strip by the displaced
length (an aircraft lands past it). Closed rows, helipads and water lanes
are left out and said so; a row that cannot be a runway (no threshold
coordinates, no length) is refused with its row id, not guessed at.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

from .. import units
from ..errors import CompanionError
from ..geo import LocalFrame, bearing

DEFAULT_WIDTH_FT = 75.0          # a row without a width: a typical general-aviation strip
PATTERN_ALTITUDE_FT_AGL = 1000.0   # AC 90-66C: 1,000 ft above the field for piston aircraft
WATER = {"WATER", "WAT", "W"}


class AirportImportError(CompanionError, ValueError):
    """Data that cannot make an airport file: the file, the row and what is wrong."""


@dataclass
class RunwayEnd:
    ident: str
    lat: float                   # the landing threshold (displacement applied)
    lon: float
    elevation_ft: float | None
    heading_deg: float           # true, toward the far threshold (from the coordinates)
    displaced_ft: float
    opposite: str
    width_ft: float
    surface: str
    row: str                     # runways.csv id


@dataclass
class ImportedAirport:
    ident: str
    name: str
    elevation_ft: float
    reference: tuple[float, float] | None       # airports.csv's point, else the thresholds' centroid
    ends: list[RunwayEnd]
    skipped: list[str] = field(default_factory=list)    # what was left out, and why


def read_csv(path: Path, what: str) -> list[dict]:
    try:
        with Path(path).open(newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError:
        raise AirportImportError(f"{path}: file not found (OurAirports' {what})") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise AirportImportError(f"{path}: not a CSV file ({exc})") from None
    return rows


RUNWAY_COLUMNS = ("airport_ident", "le_ident", "le_latitude_deg", "le_longitude_deg", "he_ident",
                  "he_latitude_deg", "he_longitude_deg")


def import_airport(ident: str, runways_csv: Path, airports_csv: Path | None = None, *,
                   skip: tuple[str, ...] = ()) -> ImportedAirport:
    """The airport `ident` from OurAirports' CSVs. `skip`: strips ("13/31")
    to leave out on purpose (a row that would be refused, say)."""
    rows = read_csv(runways_csv, "runways.csv")
    if rows and (missing := [c for c in RUNWAY_COLUMNS if c not in rows[0]]):
        raise AirportImportError(f"{runways_csv}: not OurAirports' runways.csv (no column {missing[0]!r})")
    key = ident.upper()
    mine = [r for r in rows if r["airport_ident"].upper() == key]
    if not mine:
        raise AirportImportError(f"{runways_csv}: no runways for airport {ident!r}")
    info = _airport_row(airports_csv, key) if airports_csv else None
    ends, skipped = [], []
    wanted_skips = {s.upper() for s in skip}
    for r in mine:
        strip = f"{r['le_ident']}/{r['he_ident']}".upper()
        why = _left_out(r, strip, wanted_skips)
        if why:
            skipped.append(f"{strip} (row {r.get('id', '?')}): {why}")
            continue
        ends.extend(_ends(r, runways_csv))
    strips = [f"{r['le_ident']}/{r['he_ident']}".upper() for r in mine]
    if unknown := wanted_skips - set(strips):
        raise AirportImportError(f"--skip {', '.join(sorted(unknown))}: {key} has no such runway "
                                 f"(it has {', '.join(strips)})")
    if not ends:
        raise AirportImportError(f"{runways_csv}: {key} has no runway to land on ({'; '.join(skipped)})")
    idents = [e.ident for e in ends]
    if len(set(idents)) != len(idents):
        raise AirportImportError(f"{runways_csv}: {key} names a runway end twice ({idents})")
    if info is not None and info.get("elevation_ft", "").strip():
        elevation = _number(info, "elevation_ft", airports_csv, info.get("id", "?"))
    else:        # FAA: the airport's elevation is the highest point of its usable runways
        known = [e.elevation_ft for e in ends if e.elevation_ft is not None]
        if not known:
            raise AirportImportError(f"{runways_csv}: {key}'s runways give no elevation; give --airports "
                                     f"(airports.csv) or --elevation-ft")
        elevation = max(known)
    reference = None
    if info is not None and info.get("latitude_deg", "").strip():
        reference = (_number(info, "latitude_deg", airports_csv, info.get("id", "?")),
                     _number(info, "longitude_deg", airports_csv, info.get("id", "?")))
    name = (info or {}).get("name") or key
    return ImportedAirport(key, name, elevation, reference, ends, skipped)


def _airport_row(path: Path, key: str) -> dict:
    rows = read_csv(path, "airports.csv")
    if rows and "ident" not in rows[0]:
        raise AirportImportError(f"{path}: not OurAirports' airports.csv (no column 'ident')")
    for r in rows:
        if r["ident"].upper() == key:
            return r
    raise AirportImportError(f"{path}: no airport {key!r}")


def _left_out(r: dict, strip: str, skips: set[str]) -> str | None:
    if strip in skips:
        return "--skip"
    if r.get("closed", "0").strip() == "1":
        return "closed"
    le, he = r["le_ident"].strip().upper(), r["he_ident"].strip().upper()
    if not he or (le.startswith("H") and le[1:].isdigit()):
        return "a helipad"
    if r.get("surface", "").strip().upper() in WATER:
        return "a water lane"
    return None


def _number(r: dict, column: str, path, row) -> float:
    text = r.get(column, "").strip()
    try:
        value = float(text)
    except ValueError:
        raise AirportImportError(f"{path}: row {row}: {column} is {text!r}, not a number") from None
    if not math.isfinite(value):
        raise AirportImportError(f"{path}: row {row}: {column} is {text!r}")
    return value


def _optional(r: dict, column: str, path, row) -> float | None:
    return _number(r, column, path, row) if r.get(column, "").strip() else None


def _ends(r: dict, path: Path) -> list[RunwayEnd]:
    """Both landing directions of one runway row."""
    row = r.get("id", "?")
    le, he = r["le_ident"].strip(), r["he_ident"].strip()
    for end in ("le", "he"):
        empty = [c for c in (f"{end}_latitude_deg", f"{end}_longitude_deg") if not r.get(c, "").strip()]
        if empty:
            raise AirportImportError(
                f"{path}: row {row} ({r['airport_ident']} {le}/{he}): no threshold coordinates for "
                f"{le if end == 'le' else he} ({', '.join(empty)} empty); the row is refused, not guessed: "
                f"add them, or leave the runway out with --skip {le}/{he}")
    lat0, lon0 = _number(r, "le_latitude_deg", path, row), _number(r, "le_longitude_deg", path, row)
    lat1, lon1 = _number(r, "he_latitude_deg", path, row), _number(r, "he_longitude_deg", path, row)
    if not (-90 <= lat0 <= 90 and -90 <= lat1 <= 90 and -180 <= lon0 <= 180 and -180 <= lon1 <= 180):
        raise AirportImportError(f"{path}: row {row} ({r['airport_ident']} {le}/{he}): coordinates out of range")
    frame = LocalFrame((lat0 + lat1) / 2, (lon0 + lon1) / 2, 0.0)
    e0, n0, _ = (float(x) for x in frame.to_local(lat0, lon0, 0.0))
    e1, n1, _ = (float(x) for x in frame.to_local(lat1, lon1, 0.0))
    length = math.hypot(e1 - e0, n1 - n0)
    listed = _optional(r, "length_ft", path, row)
    if length < 1.0 or listed == 0.0:
        raise AirportImportError(f"{path}: row {row} ({r['airport_ident']} {le}/{he}): a runway of zero length "
                                 f"(both ends at {lat0}, {lon0}" + (", length_ft 0)" if listed == 0.0 else ")"))
    width = _optional(r, "width_ft", path, row) or DEFAULT_WIDTH_FT
    surface = r.get("surface", "").strip()
    out = []
    for end, (ea, na), (eb, nb), opposite in (("le", (e0, n0), (e1, n1), he), ("he", (e1, n1), (e0, n0), le)):
        displaced = _optional(r, f"{end}_displaced_threshold_ft", path, row) or 0.0
        d = units.ft_to_m(displaced)
        if d < 0 or d >= length:
            raise AirportImportError(f"{path}: row {row} ({r['airport_ident']} {le}/{he}): "
                                     f"{end}_displaced_threshold_ft {displaced:g} "
                                     f"does not fit a {units.m_to_ft(length):.0f}-ft runway")
        f = d / length                      # the threshold moves this share toward the far end
        lat, lon, _ = (float(x) for x in frame.to_geodetic(ea + f * (eb - ea), na + f * (nb - na), 0.0))
        out.append(RunwayEnd(ident=le if end == "le" else he, lat=lat, lon=lon,
                             elevation_ft=_optional(r, f"{end}_elevation_ft", path, row),
                             heading_deg=math.degrees(bearing(ea, na, eb, nb)) % 360.0,
                             displaced_ft=displaced, opposite=opposite, width_ft=width, surface=surface,
                             row=str(row)))
    return out


def airport_toml(a: ImportedAirport, *, right: tuple[str, ...] = (), pattern_ft_agl: float = PATTERN_ALTITUDE_FT_AGL,
                 calm_wind_runway: str | None = None, source: str = "") -> str:
    """The airport file (params/airports/*.toml) for an imported airport."""
    idents = [e.ident for e in a.ends]
    if unknown := [r for r in right if r not in idents]:
        raise AirportImportError(f"--right {' '.join(unknown)}: {a.ident} has no such runway end "
                                 f"(it has {' '.join(idents)})")
    if calm_wind_runway is not None and calm_wind_runway not in idents:
        raise AirportImportError(f"--calm-wind {calm_wind_runway}: {a.ident} has no such runway end "
                                 f"(it has {' '.join(idents)})")
    # the calm-wind runway: the one named, else the longest strip's low-numbered end
    calm = calm_wind_runway or max(a.ends[::2], key=lambda e: _strip_length(a, e)).ident
    title = a.name if a.name == a.ident else f"{a.name} ({a.ident})"
    lines = [f"# {title}, imported from OurAirports (public domain){source}.",
             f"# Runways: {', '.join(f'{e.ident}/{e.opposite}' for e in a.ends[::2])}; traffic left "
             f"unless named right ({', '.join(right) or 'none'}). Thresholds are the landing thresholds "
             "(displaced thresholds applied).",
             *(f"# left out: {s}" for s in a.skipped),
             f'icao = "{a.ident}"',
             f"name = {_quote(a.name)}",
             f"field_elevation_ft = {a.elevation_ft:g}",
             f"pattern_altitude_ft_agl = {pattern_ft_agl:g}",
             f'calm_wind_runway = "{calm}"',
             "calm_wind_kt = 3"]
    if a.reference is not None:
        lines += [f"reference_lat_deg = {a.reference[0]:.6f}", f"reference_lon_deg = {a.reference[1]:.6f}"]
    for e in a.ends:
        lines += ["", "[[runways]]", f'ident = "{e.ident}"',
                  f"threshold_lat_deg = {e.lat:.7f}", f"threshold_lon_deg = {e.lon:.7f}",
                  f'opposite = "{e.opposite}"', f'pattern = "{"right" if e.ident in right else "left"}"',
                  f"width_ft = {e.width_ft:g}", f"heading_deg_true = {e.heading_deg:.1f}"]
        if e.elevation_ft is not None:
            lines.append(f"threshold_elevation_ft = {e.elevation_ft:g}")
        if e.displaced_ft:
            lines.append(f"displaced_threshold_ft = {e.displaced_ft:g}")
        if e.surface:
            lines.append(f"surface = {_quote(e.surface)}")
        lines.append(f"# runways.csv row {e.row}")
    lines += ["", "[trajair]", f'origin_runway = "{a.ends[0].ident}"', ""]
    return "\n".join(lines)


def _strip_length(a: ImportedAirport, e: RunwayEnd) -> float:
    far = next(o for o in a.ends if o.ident == e.opposite)
    frame = LocalFrame(e.lat, e.lon, 0.0)
    x, y, _ = frame.to_local(far.lat, far.lon, 0.0)
    return float(math.hypot(x, y))


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'
