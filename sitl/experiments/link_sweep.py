"""`sitl link-sweep`: the companion flown through a bad link, impairment by
impairment, several flights each: landing rate (with its 95 % interval) and
the closest approach, as the SITL measured them.

Each flight is three processes, as in the field: `sitl run` paced at
`speedup` (no lockstep: a real link does not wait), a relay between the
vehicle's endpoint and the companion, and `companion run`. The relay's
delays are vehicle seconds divided by the speedup; an outage is wall
seconds, as the companion's and the vehicle's link-loss timers are (at
8x, 10 s of outage is 80 s of flight, the watchdog holding the aircraft
in LOITER meanwhile).
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from companion.link.mavlink import free_udp_port
from sitl.experiments.companions import CompanionProcess
from sitl.experiments.stats import wilson
from sitl.mavlink.relay import Impairment, UdpRelay


@dataclass(frozen=True)
class LinkCase:
    name: str
    loss: float = 0.0
    delay_s: float = 0.0           # vehicle seconds, each way
    jitter_s: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    outage_s: float = 0.0          # wall seconds of silence both ways ...
    outage_every_s: float = 0.0    # ... every this many wall seconds ...
    outage_first_s: float = 0.0    # ... the first this long after the start

    def impairment(self, speedup: float, seed: int) -> Impairment:
        return Impairment(self.loss, self.delay_s / speedup, self.jitter_s / speedup, self.duplicate,
                          self.reorder, seed=seed)


CASES = (
    LinkCase("clean"),
    LinkCase("10 % loss", loss=0.10),
    LinkCase("30 % loss", loss=0.30),
    LinkCase("500 ms delay, 100 ms jitter", delay_s=0.5, jitter_s=0.1),
    LinkCase("30 % loss + 500 ms delay", loss=0.30, delay_s=0.5, jitter_s=0.1),
    LinkCase("5 % duplicated, 5 % reordered", duplicate=0.05, reorder=0.05),
    LinkCase("10-s outage every 40 s", outage_s=10.0, outage_every_s=40.0, outage_first_s=20.0),
)


def fly_once(case: LinkCase, scenario: Path, seed: int, speedup: float, out: Path, costmap: Path,
             max_wall_s: float) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    if (out / "sitl").exists():       # this flight's earlier outputs, as the companion's folder: replaced
        shutil.rmtree(out / "sitl")
    companion_port = free_udp_port()
    relay = UdpRelay(free_udp_port(), companion_port).start()
    relay.impair(case.impairment(speedup, seed))
    comp = CompanionProcess(companion_port, out / "companion", costmap=costmap, max_wall_s=max_wall_s)
    comp.start()
    with (out / "sitl.out").open("w") as log:
        sitl = subprocess.Popen([sys.executable, "-m", "sitl.cli", "run", "--scenario", str(scenario),
                                 "--speedup", f"{speedup:g}", "--seed", str(seed), "--out", str(out / "sitl"),
                                 "--endpoint", f"udpout:127.0.0.1:{relay.listen_port}"],
                                stdout=log, stderr=subprocess.STDOUT)
    wall0 = time.monotonic()
    outages = 0
    next_cut = wall0 + case.outage_first_s if case.outage_s else None
    try:
        while comp.running and sitl.poll() is None and time.monotonic() - wall0 < max_wall_s:
            if next_cut is not None and time.monotonic() >= next_cut:
                relay.cut(case.outage_s)
                outages += 1
                next_cut += case.outage_every_s
            time.sleep(0.1)
    finally:
        comp.stop()
        if sitl.poll() is None:
            sitl.terminate()
        try:
            sitl.wait(30)
        except subprocess.TimeoutExpired:
            sitl.kill()
            sitl.wait()
        stats = relay.stats
        relay.stop()
    try:
        sim = json.loads((out / "sitl" / "summary.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        sim = None
    own = next((a for a in sim["aircraft"] if a["controller"] == "mavlink"), None) if sim else None
    c = comp.summary() or {}
    return {"case": case.name, "seed": seed, "landed": bool(own and own["outcome"] == "landed" and c.get("landed")),
            "outcome": own["outcome"] if own else "no sitl summary", "companion_state": c.get("state"),
            "min_separation_m": own["min_separation_m"] if own else None,
            "los_s": own["los_s"] if own else None, "nmac_s": own["nmac_s"] if own else None,
            "go_arounds": c.get("go_arounds"), "failsafes": c.get("failsafes"),
            "watchdog_trips": own["mavlink"]["watchdog_trips"] if own else None,
            "unanswered": sum((c.get("commands") or {}).get("timeouts", {}).values()),
            "lost": stats.lost_to_companion + stats.lost_to_vehicle,
            "dropped_in_outages": stats.dropped_to_companion + stats.dropped_to_vehicle,
            "outages": outages,
            "wall_s": round(time.monotonic() - wall0, 1)}


def sweep(cases, scenario: Path, seeds: list[int], speedup: float, out: Path, costmap: Path,
          max_wall_s: float, progress=print) -> list[dict]:
    flights = []
    for case in cases:
        for seed in seeds:
            folder = out / case.name.replace(" ", "_").replace("%", "pc").replace(",", "") / f"seed{seed}"
            r = fly_once(case, scenario, seed, speedup, folder, costmap, max_wall_s)
            flights.append(r)
            progress(f"{case.name}, seed {seed}: {r['outcome']}, closest {r['min_separation_m']} m, "
                     f"{r['go_arounds']} go-arounds, {r['failsafes']} failsafes ({r['wall_s']:.0f} s)")
    return flights


def table(flights: list[dict], speedup: float) -> str:
    lines = ["| link | flights | landed [95 %] | closest approach (worst flight) | LoS / NMAC s | "
             "go-arounds | outages, failsafes | watchdog trips | commands unanswered |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name in dict.fromkeys(f["case"] for f in flights):
        fs = [f for f in flights if f["case"] == name]
        k, n = sum(f["landed"] for f in fs), len(fs)
        lo, hi = wilson(k, n)
        seps = [f["min_separation_m"] for f in fs if f["min_separation_m"] is not None]
        rate = f"{100 * k / n:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"
        if not seps:
            lines.append(f"| {name} | {n} | {rate} | - | - | - | - | - | - |")
            continue
        total = {key: sum(f.get(key) or 0 for f in fs) for key in
                 ("los_s", "nmac_s", "go_arounds", "outages", "failsafes", "watchdog_trips", "unanswered")}
        lines.append(f"| {name} | {n} | {rate} | {min(seps):.0f} m | {total['los_s']} / {total['nmac_s']} | "
                     f"{total['go_arounds']} | {total['outages']}, {total['failsafes']} | {total['watchdog_trips']} | "
                     f"{total['unanswered']} |")
    lines.append(f"\nThe SITL paced at {speedup:g}x real time, no lockstep; delays are vehicle time, outages wall time.")
    return "\n".join(lines) + "\n"
