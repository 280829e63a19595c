"""`companion plot LOG_DIR`: the flight's picture (PNG): the ownship's track
coloured by what the companion was doing, the traffic as ADS-B reported it,
the reference pattern, every decision, and the changes of state."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..autonomy.pilot import GO_AROUND_EVENTS
from ..autonomy.records import state_from_record
from .plotting import draw_runways, finish_map, picture_path, plt
from .flightlog import FlightLog

STATE_COLOURS = {"WAITING": "0.6", "FLYING": "tab:blue", "LANDING": "tab:green", "LANDED": "tab:green",
                 "STANDBY": "tab:orange", "FAILSAFE": "tab:red", "CONNECTING": "0.6"}


def plot_flight(folder: Path, out: Path | None = None) -> Path:
    log = FlightLog.read(folder)
    airport = log.airport()
    out = picture_path(out, "flight.png") if out else Path(folder) / "flight.png"
    fig, ax = plt.subplots(figsize=(9, 9))
    draw_runways(ax, airport)
    lim = 3.0
    for name, tr in log.traffic.items():
        ax.plot(tr[:, 1] / 1000, tr[:, 2] / 1000, "-", color="0.55", lw=0.8)
        ax.annotate(name, (tr[0, 1] / 1000, tr[0, 2] / 1000), fontsize=7, color="0.4")
        lim = max(lim, float(np.abs(tr[:, 1:3]).max()) / 1000 + 0.5)
    for ref in log.of_type("reference"):
        start = state_from_record(ref["start"])
        rules = replace(log.rules(), base_extension=float(ref.get("base_extension_m", 0.0)))
        path = airport.pattern_path(ref["runway"], start, rules)
        ax.plot(path.points[:, 0] / 1000, path.points[:, 1] / 1000, "--", color="tab:blue", lw=0.8, alpha=0.5)
    own = log.own
    if len(own):
        states = [log.state_at(t) for t in own[:, 0]]
        start = 0
        for k in range(1, len(own) + 1):
            if k == len(own) or states[k] != states[start]:
                seg = own[start:k + 1]
                ax.plot(seg[:, 1] / 1000, seg[:, 2] / 1000, "-", lw=2.0,
                        color=STATE_COLOURS.get(states[start], "k"))
                start = k
        ax.plot(own[0, 1] / 1000, own[0, 2] / 1000, "o", color="tab:blue")
        lim = max(lim, float(np.abs(own[:, 1:3]).max()) / 1000 + 0.5)
        for d in log.of_type("decision"):
            i = min(np.searchsorted(own[:, 0], d["t"]), len(own) - 1)
            marker = "x" if d.get("fallback") else "."
            ax.plot(own[i, 1] / 1000, own[i, 2] / 1000, marker, color="k", ms=5)
        for r in log.of_type("event"):
            if r["what"].startswith(GO_AROUND_EVENTS):
                i = min(np.searchsorted(own[:, 0], r["t"]), len(own) - 1)
                ax.plot(own[i, 1] / 1000, own[i, 2] / 1000, "^", color="tab:red", ms=8)
        for r in log.of_type("state"):
            if r["t"] is None or r["to"] in ("WAITING", "FLYING"):
                continue
            i = min(np.searchsorted(own[:, 0], r["t"]), len(own) - 1)
            ax.annotate(r["to"], (own[i, 1] / 1000, own[i, 2] / 1000), fontsize=7,
                        color=STATE_COLOURS.get(r["to"], "k"), xytext=(4, 4), textcoords="offset points")
    for state, colour in STATE_COLOURS.items():
        if state in ("CONNECTING", "LANDED"):
            continue
        ax.plot([], [], "-", color=colour, lw=2, label=state)
    ax.plot([], [], "-", color="0.55", lw=0.8, label="traffic (ADS-B)")
    ax.plot([], [], "--", color="tab:blue", lw=0.8, label="reference pattern")
    ax.plot([], [], ".", color="k", label="decision (x: fallback)")
    ax.plot([], [], "^", color="tab:red", label="go-around / missed approach")
    s = log.summary or {}
    near = log.closest_traffic(airport.field_elevation)
    title = (f"{airport.icao} runway {s.get('runway', '?')}: {s.get('state', 'in flight')}, "
             f"{len(log.of_type('decision'))} decisions, {s.get('failsafes', 0)} failsafes"
             + (f"; closest traffic {near[0]} {near[1]:.0f} m (ADS-B)" if near else ""))
    finish_map(fig, ax, lim, title, out)
    return out
