"""`companion airport import`: an airport file from OurAirports' data,
checked by loading it as a flight would before it is written."""
from __future__ import annotations

import tempfile
from dataclasses import replace
from pathlib import Path

from ..airspace.airport import load_airport
from ..airspace.ourairports import airport_toml, import_airport
from ..config import params_path
from ..errors import UsageError


def import_command(args) -> str:
    out = args.out or params_path("airports", f"{args.ident.lower()}.toml")
    if out.exists() and not args.force:
        raise UsageError(f"{out} exists: give --force to replace it, or --out another file (nothing was written)")
    airport = import_airport(args.ident, args.runways, args.airports, skip=tuple(args.skip))
    if args.elevation_ft is not None:
        airport = replace(airport, elevation_ft=args.elevation_ft)
    if args.name:
        airport = replace(airport, name=args.name)
    command = f" by `companion airport import {airport.ident}" + "".join(
        f" {flag} {' '.join(v) if isinstance(v, list) else v}"
        for flag, v in (("--right", args.right), ("--pattern-altitude-ft-agl", args.pattern_altitude_ft_agl
                                                   if args.pattern_altitude_ft_agl != 1000.0 else None),
                        ("--name", f'"{args.name}"' if args.name else None),
                        ("--elevation-ft", args.elevation_ft), ("--calm-wind", args.calm_wind),
                        ("--skip", args.skip)) if v) + "`"
    text = airport_toml(airport, right=tuple(args.right), pattern_ft_agl=args.pattern_altitude_ft_agl,
                        calm_wind_runway=args.calm_wind, source=command)
    with tempfile.TemporaryDirectory() as tmp:     # what a flight would load, before it replaces anything
        trial = Path(tmp) / out.name
        trial.write_text(text)
        loaded = load_airport(trial)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    runways = ", ".join(f"{r.ident} ({'right' if r.pattern_side < 0 else 'left'}, {r.length:.0f} m)"
                        for r in loaded.runways)
    notes = "".join(f"\n  left out: {s}" for s in airport.skipped)
    return (f"wrote {out}: {loaded.name}, field {airport.elevation_ft:g} ft, pattern "
            f"{args.pattern_altitude_ft_agl:g} ft above it; runways {runways}{notes}")
