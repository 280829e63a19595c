"""Self-play outputs a person reads: the paper-layout table and episode plots."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from companion.airspace.airport import Airport
from companion.app.plotting import draw_runways, finish_map, plt

PLANNER_LABELS = {"sorts": "SoRTS", "ablation": "Ablation", "pattern": "Human (pattern pilots)",
                  "pattern-avoid": "Pattern pilots + ArduPlane avoidance",
                  "daa": "Reference following + DAA bands"}
PAPER = {  # the paper's self-play table, success / LS / timeout / offtrack (%) and RE (km)
    ("ablation", 2): (88.0, 12.0, 0.0, 0.0, 2.05), ("sorts", 2): (92.5, 4.0, 1.0, 2.5, 2.15),
    ("ablation", 3): (74.7, 18.0, 5.3, 2.0, 2.02), ("sorts", 3): (86.3, 12.7, 0.3, 0.7, 2.03),
    ("ablation", 4): (74.0, 18.5, 5.3, 3.2, 2.09), ("sorts", 4): (86.0, 13.0, 0.75, 0.25, 2.07),
    ("ablation", 5): (69.4, 21.2, 6.2, 3.2, 2.04), ("sorts", 5): (81.8, 16.4, 1.6, 0.2, 2.06),
}


def table_markdown(summaries: list[dict]) -> str:
    """The paper's self-play table layout, one row per (agents, planner),
    with our extra columns and the paper's figures beside ours."""
    rank = {"pattern": 0, "pattern-avoid": 1, "daa": 2, "ablation": 3, "sorts": 4}
    expanded = [r for s in summaries for r in (s.get("by_planner", {}).values() or [s])]
    rows = sorted(expanded, key=lambda s: (s["agents"], s.get("mix") is not None, s.get("mix") or "",
                                           rank.get(s["planner"], 5), s.get("social") != "cv",
                                           s.get("turbulence") or ""))

    def pct(x):
        return "-" if x is None else f"{100 * x:.1f}"

    def with_ci(s, name):          # the rate and its 95 % interval (older summaries: the rate)
        ci = s.get("ci95", {}).get(name)
        return pct(s[name]) + (f" [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}]" if ci else "")
    lines = [
        "| # Agents | Algorithm | Success (↑%) | LS (↓%) | Timeout (↓%) | Offtrack (↓%) | "
        "Ground (↓%) | RE (km) | NMAC (%) | LoS 0.3 km (%) | Close landings (%) | p50 / p99 ms | "
        "Success − SoRTS [95 %], p | Paper S / LS / T / O / RE |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in rows:
        paper = None if s.get("mix") else PAPER.get((s["planner"], s["agents"]))
        ptxt = " / ".join(f"{v:g}" for v in paper) if paper else "-"
        re = "-" if s["reference_error_km"] is None else f"{s['reference_error_km']:.2f}"
        label = _label(s)
        lines.append(
            f"| {s['agents']} | {label} | "
            f"{with_ci(s, 'success')} | {with_ci(s, 'los')} | {pct(s['timeout'])} | {pct(s['offtrack'])} | "
            f"{pct(s['ground'])} | {re} | {with_ci(s, 'nmac')} | {pct(s['los_300m'])} | "
            f"{pct(s.get('close_landings'))} | "
            f"{_ms(s['decision_ms_p50'])} / {_ms(s['decision_ms_p99'])} | {_versus(s)} | {ptxt} |")
    episodes = sorted({s["episodes"] for s in summaries})
    lines += ["",
              f"{'/'.join(map(str, episodes))} episodes per row, seed {summaries[0]['seed']}, "
              f"world {summaries[0]['world']}. Rates in %, with the 95 % Wilson interval in "
              "brackets (over agents). LS: loss of separation at 0.2 km horizontal "
              "(the paper's table), checked between every pair at equal times; an agent that "
              "lost separation counts as LS whatever happened after. NMAC: < 500 ft horizontal "
              "and < 100 ft vertical. Close landings: crossed the threshold less than the runway "
              "occupancy time (30 s) after the previous landing. RE: mean distance from the executed path to the reference "
              "path over successful agents (the paper's RE is defined differently, so compare "
              "trends, not values). Success − SoRTS: this row's success minus SoRTS's (learned "
              "model) on the same episodes, the interval from a bootstrap over episodes and p from an "
              "exact sign test over the episodes that differ; **bold** where p < 0.05."]
    lines += ["", *aviation_table(rows)]
    return "\n".join(lines) + "\n"


def _label(s: dict) -> str:
    label = PLANNER_LABELS.get(s["planner"], s["planner"])
    if s.get("social"):
        label += f" ({'CV' if s['social'] == 'cv' else s['social']})"
    if s.get("mix"):
        label += f", {s['agent_flights'] // max(s['episodes'], 1)} of mix {s['mix']}"
    if s.get("turbulence") not in (None, "none"):
        label += f", {s['turbulence']} turbulence"
    return label


def _versus(s: dict, rate: str = "success") -> str:
    v = s.get("versus_sorts", {}).get(rate)
    if v is None:
        return "-"
    lo, hi = v["ci95"]
    p = "p < 0.0001" if v["p_value"] < 1e-4 else f"p {v['p_value']:.2g}"
    text = f"{100 * v['difference']:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}], {p}"
    return f"**{text}**" if v["significant"] else text


def aviation_table(rows: list[dict]) -> list[str]:
    """The same rows on the metrics aviation uses (summaries that have them)."""
    rows = [s for s in rows if "wcv" in s]
    if not rows:
        return []

    def num(x, fmt):
        return "-" if x is None else format(x, fmt)
    out = ["| # Agents | Algorithm | NMAC (%) | NMAC − SoRTS [95 %], p | Well clear lost (%) | "
           "s in WCV / in LoS per agent | Closest pair: min / p5 / median (m) | Flight time (median s) | "
           "Track / reference | Go-arounds / 360s per agent |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for s in rows:
        ci = s["ci95"]
        pc = s["pair_closest_m"]
        out.append(
            f"| {s['agents']} | {_label(s)} | {100 * s['nmac']:.1f} [{100 * ci['nmac'][0]:.1f}, "
            f"{100 * ci['nmac'][1]:.1f}] | {_versus(s, 'nmac')} | {100 * s['wcv']:.1f} [{100 * ci['wcv'][0]:.1f}, {100 * ci['wcv'][1]:.1f}] | "
            f"{s['wcv_s_per_agent']:.1f} / {s['los_s_per_agent']:.1f} | "
            f"{num(pc['min'], '.0f')} / {num(pc['p5'], '.0f')} / {num(pc['p50'], '.0f')} | "
            f"{num(s['flight_time_s_median'], '.0f')} | {num(s['track_ratio_mean'], '.3f')} | "
            f"{s['go_arounds_per_agent']:.2f} / {s['orbits_per_agent']:.2f} |")
    out += ["", "Rates over agents with their 95 % Wilson interval. NMAC: < 500 ft horizontal and < 100 ft "
            "vertical. Well clear: DO-365's terminal-area volume (< 1500 ft horizontal and < 450 ft "
            "vertical). Seconds inside the volume of anyone, per agent. Closest pair: each pair's closest "
            "horizontal approach in the episode, over all pairs. Flight time, track length against the "
            "reference path's (to the threshold) over the agents that landed; go-arounds and 360s over "
            "all agents, a 360 being 340° of turn one way within 240 s of the track."]
    return out


def _ms(x) -> str:
    return "-" if x is None else f"{x:.0f}"


def plot_rates(summaries: list[dict], path: Path, rates=("success", "nmac", "wcv")) -> None:
    """Each rate against the number of agents, one line per planner, with
    its 95 % Wilson interval as bars (the big table at a glance)."""
    rows = [r for s in summaries for r in (s.get("by_planner", {}).values() or [s]) if not r.get("mix")]
    rates = [r for r in rates if any(r in s for s in rows)]
    fig, axes = plt.subplots(1, len(rates), figsize=(4.6 * len(rates), 4.2), squeeze=False)
    labels = sorted({_label(s) for s in rows})
    for ax, rate in zip(axes[0], rates, strict=True):
        for k, label in enumerate(labels):
            mine = sorted((s for s in rows if _label(s) == label and rate in s), key=lambda s: s["agents"])
            if not mine:
                continue
            x = np.array([s["agents"] for s in mine]) + 0.06 * (k - (len(labels) - 1) / 2)
            y = np.array([100 * s[rate] for s in mine])
            ci = np.array([s.get("ci95", {}).get(rate, [s[rate], s[rate]]) for s in mine]) * 100
            ax.errorbar(x, y, yerr=[y - ci[:, 0], ci[:, 1] - y], marker="o", ms=4, capsize=3, lw=1.2, label=label)
        ax.set_xlabel("agents")
        ax.set_ylabel(f"{rate} (% of agent flights)")
        ax.set_xticks(sorted({s["agents"] for s in rows}))
        ax.grid(alpha=0.3)
        ax.set_title({"success": "Success", "nmac": "NMAC (500 ft / 100 ft)",
                      "wcv": "Well clear lost (DO-365 terminal)"}.get(rate, rate), fontsize=10)
    episodes = "/".join(str(e) for e in sorted({s["episodes"] for s in rows}))
    fig.suptitle(f"{episodes} episodes per point, seed {rows[0]['seed']}, world {rows[0]['world']}; "
                 "bars: 95 % Wilson intervals", fontsize=9)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_tracks(tracks: dict, airport: Airport, path: Path, title: str, notes: dict | None = None) -> None:
    """Tracks (id -> (T, 2) east/north metres) over the airport; `notes` label them."""
    fig, ax = plt.subplots(figsize=(8, 8))
    draw_runways(ax, airport)
    colors = plt.cm.tab10.colors
    lim = 3.0
    for k, (ident, pts) in enumerate(tracks.items()):
        pts = np.asarray(pts, dtype=float) / 1000
        if len(pts) == 0:
            continue
        c = colors[k % len(colors)]
        label = f"{ident}: {notes[ident]}" if notes and ident in notes else ident
        ax.plot(pts[:, 0], pts[:, 1], "-", color=c, lw=1.4, label=label)
        ax.plot(pts[0, 0], pts[0, 1], "o", color=c)
        lim = max(lim, float(np.abs(pts).max()) + 0.5)
    finish_map(fig, ax, lim, title, path)


def plot_episode(ep: dict, airport: Airport, path: Path, title: str) -> None:
    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    draw_runways(ax, airport)
    colors = plt.cm.tab10.colors
    mixed = len({a.get("planner") for a in ep["agents"]}) > 1
    for k, a in enumerate(ep["agents"]):
        c = colors[k % len(colors)]
        ref = np.array(a["reference"]) / 1000
        trk = np.array(a["track"]) / 1000
        who = f"{a['id']} ({PLANNER_LABELS.get(a['planner'], a['planner'])})" if mixed else a["id"]
        ax.plot(ref[:, 0], ref[:, 1], "--", color=c, lw=1, alpha=0.6)
        ax.plot(trk[:, 0], trk[:, 1], "-", color=c, lw=1.6, label=f"{who}: {a['outcome']}")
        ax.plot(trk[0, 0], trk[0, 1], "o", color=c)
        for p in a["los_points"]:
            ax.plot(p["at"][0] / 1000, p["at"][1] / 1000, "x", color="red", ms=10, mew=2)
    ax.set_aspect("equal")
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.grid(alpha=0.3)
    ax.set_title(f"{title}\nrunway {ep['runway']}, wind {ep['wind_from_deg']:.0f}° at "
                 f"{ep['wind_kt']:.0f} kt (dashed: reference, x: loss of separation)", fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    lim = max(10.5, max(abs(v) for a in ep["agents"] for p in a["track"] for v in p[:2]) / 1000 + 0.5)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def pick_episodes_to_plot(results: list[dict], count: int) -> list[dict]:
    """The first episodes, plus the first ones with a failure."""
    first = results[: max(1, count // 2)]
    failed = [e for e in results if e not in first
              and any(a["outcome"] != "success" for a in e["agents"])]
    picked = first + failed[: count - len(first)]
    return picked[:count] if count > 0 else []




def plot_traffic(result, airport: Airport, path: Path, start_s: float, end_s: float, title: str) -> None:
    """Tracks of a traffic scene between two times (arrivals blue, departures orange)."""
    fig, ax = plt.subplots(figsize=(8, 8))
    draw_runways(ax, airport)
    for f in result.flights:
        frames, pts = np.array(f.frames), np.array(f.points)
        if len(pts) == 0:
            continue
        sel = (frames >= start_s) & (frames < end_s)
        if sel.sum() > 1:
            ax.plot(pts[sel, 0] / 1000, pts[sel, 1] / 1000, lw=0.7,
                    color="tab:blue" if f.kind == "arrival" else "tab:orange")
    ax.set_aspect("equal")
    ax.set_xlim(-12, 12)
    ax.set_ylim(-12, 12)
    ax.grid(alpha=0.3)
    ax.set_xlabel("east (km)")
    ax.set_ylabel("north (km)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
