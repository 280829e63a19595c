"""`companion demo`: the SITL (`sitl run`, its default scenario, as fast as
it goes, in lockstep with the companion) and a companion (`companion run`)
against it over loopback UDP, as two separate processes, flown to a landing
among the scenario's traffic. Prints the outcome, writes `summary.json`
and the flight's plot into the output folder; exits 1 unless the ownship
landed with no loss of separation and no NMAC."""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from tqdm import tqdm

from ..aircraft import response_for
from ..airspace.airport import DEFAULT_PATTERN_RULES, load_airport
from ..config import ConfigError, load_toml, params_path, resolve
from ..link.mavlink import free_udp_port
from ..sorts import DEFAULT_SORTS_PARAMS
from .costmap_cache import cached_map
from .plot import plot_flight
from .records import SUMMARY

STATUS = re.compile(r"companion: t=\s*(\d+) s \| (\w+)\s*\| (\S+)")
MARKER = ".companion-demo"


def _relay(proc: subprocess.Popen, sink: list, on_line) -> threading.Thread:
    def pump():
        for line in proc.stdout:
            sink.append(line.rstrip("\n"))
            on_line(line.rstrip("\n"))
    th = threading.Thread(target=pump, daemon=True)
    th.start()
    return th


def _stop(proc: subprocess.Popen, timeout: float = 30.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def demo(out: Path, scenario: Path | None = None, timeout_s: float | None = None, crowd: int | None = None,
         speedup: float | None = None, autopilot: str = "sitl", airport: Path | None = None,
         pilots: Path | None = None, seed: int | None = None) -> int:
    if speedup is not None and not 0 < speedup <= 1000:
        raise ConfigError(f"--speedup must be within (0, 1000], got {speedup:g}")
    if crowd is not None and not 0 <= crowd <= 500:
        raise ConfigError(f"--crowd must be within 0..500 aircraft, got {crowd}")
    if pilots is not None and not Path(pilots).is_file():
        raise ConfigError(f"--pilots {pilots}: no such file")
    if timeout_s is None:          # the scenario allows 1800 s of flight
        timeout_s = 600.0 if speedup is None else 1800.0 / speedup + 300.0
    out = Path(out).resolve()
    if out.exists():
        if not out.is_dir():
            raise ConfigError(f"--out {out}: is a file, expected a folder")
        if any(out.iterdir()) and not (out / MARKER).exists():
            raise ConfigError(f"--out {out}: not empty and not a previous demo's folder; "
                              "give a new or empty folder")
        shutil.rmtree(out)                # a previous demo's outputs: replaced
    out.mkdir(parents=True)
    (out / MARKER).write_text("written by companion demo; the next demo into this folder replaces it\n")
    scenario = Path(scenario or params_path("scenarios", "kbtp_arrival.toml")).resolve()
    wall0 = time.monotonic()
    if airport is not None:
        airport = Path(airport).resolve()
        load_airport(airport)                  # a bad file refused before anything starts
    elif scenario_airport(scenario) is not None:
        airport = scenario_airport(scenario)
    field = airport or params_path("airports", "kbtp.toml")
    costmap = cached_map(field, DEFAULT_PATTERN_RULES, DEFAULT_SORTS_PARAMS).resolve()
    at = [] if airport is None else ["--airport", str(airport)]
    port = free_udp_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    py = sys.executable
    # the planner predicts the aircraft as its autopilot flies it (the aircraft file's response for it)
    response = ["--response", response_for(autopilot)]
    companion = subprocess.Popen(
        [py, "-m", "companion.cli", "run", "--connect", f"udpin:127.0.0.1:{port}", "--log-dir",
         str(out / "companion"), "--exit-when-landed", "--costmap", str(costmap), *response, *at],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    pace = ["--fast"] if speedup is None else ["--speedup", f"{speedup:g}"]
    extra = [] if crowd is None else ["--crowd", str(crowd)]
    if autopilot != "sitl":
        extra += ["--autopilot", autopilot]
    if pilots is not None:
        extra += ["--pilots", str(Path(pilots).resolve())]
    if seed is not None:
        extra += ["--seed", str(seed)]
    sitl = subprocess.Popen(
        [py, "-m", "sitl.cli", "run", "--scenario", str(scenario), *pace, "--lockstep",
         "--out", str(out / "sitl"), "--endpoint", f"udpout:127.0.0.1:{port}", *extra, *at],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    print(f"companion demo: SITL (pid {sitl.pid}) and companion (pid {companion.pid}) over "
          f"udp 127.0.0.1:{port}; scenario {scenario.name}", flush=True)
    comp_lines, sitl_lines = [], []
    bar = tqdm(desc="sim", unit=" s", disable=None, file=sys.stderr, bar_format="{desc}: {n:.0f} s {postfix}")
    seen = {"state": None}

    def on_companion(line: str) -> None:
        m = STATUS.match(line)
        if m:
            t, state, mode = int(m.group(1)), m.group(2), m.group(3)
            bar.n = t
            bar.set_postfix_str(f"{state} {mode}")
            if state != seen["state"]:
                seen["state"] = state
                bar.write(f"  t={t:4d} s  {state:<9} ({mode})")
        elif "error" in line.lower() or "Traceback" in line:
            bar.write("  companion: " + line)

    def on_sitl(line: str) -> None:
        if "error" in line.lower() or "Traceback" in line or "crashed" in line:
            bar.write("  sitl: " + line)
    threads = [_relay(companion, comp_lines, on_companion), _relay(sitl, sitl_lines, on_sitl)]
    timed_out = False
    try:
        while companion.poll() is None:
            if time.monotonic() - wall0 > timeout_s:
                timed_out = True
                break
            if sitl.poll() is not None:
                break                         # the sim ended first (its duration, or an error)
            time.sleep(0.1)
    finally:
        _stop(companion)
        _stop(sitl)
        for th in threads:
            th.join(5)
        bar.close()
    wall = time.monotonic() - wall0
    refused = _sitl_refused(sitl.returncode, sitl_lines)
    if refused:
        raise ConfigError(refused)
    return report(out, wall, timed_out, comp_lines, sitl_lines, companion.returncode, sitl.returncode)


def scenario_airport(scenario: Path) -> Path | None:
    """The airport file a scenario names (the companion must fly at it too)."""
    try:
        cfg = load_toml(scenario)
    except ConfigError:
        return None                            # the SITL refuses it, and says why
    return resolve(scenario, cfg.string("airport", "airports/kbtp.toml")).resolve() if cfg.has("airport") else None


def _sitl_refused(rc: int | None, lines: list[str]) -> str | None:
    """The SITL's one-line error, when it refused its input (exit 2) before flying."""
    if rc != 2:
        return None
    errors = [ln for ln in lines if ln.startswith("sitl: error")]
    return errors[-1].removeprefix("sitl: error: ").removeprefix("sitl: error ") if errors else None


def report(out: Path, wall: float, timed_out: bool, comp_lines, sitl_lines, comp_rc, sitl_rc) -> int:
    sitl_summary = _read_json(out / "sitl" / SUMMARY)
    comp_summary = _read_json(out / "companion" / SUMMARY)
    if sitl_summary is None or comp_summary is None:
        print("companion demo: the flight did not complete", file=sys.stderr)
        for name, lines, rc in (("sitl", sitl_lines, sitl_rc), ("companion", comp_lines, comp_rc)):
            print(f"--- {name} (exit {rc}), last lines:", file=sys.stderr)
            for line in lines[-15:]:
                print("  " + line, file=sys.stderr)
        return 1
    aircraft = sitl_summary["aircraft"]
    own = next(a for a in aircraft if a["controller"] == "mavlink")
    plot = None
    try:
        plot = plot_flight(out / "companion", out / "flight.png")
    except Exception as exc:          # the outcome stands without its picture
        print(f"companion demo: no plot ({type(exc).__name__}: {exc})", file=sys.stderr)
    landed = own["outcome"] == "landed" and comp_summary.get("landed", False)
    safe = landed and own["los_s"] == 0 and own["nmac_s"] == 0
    cmd = comp_summary["commands"]
    accepted = sum(n for k, n in cmd["results"].items() if k.endswith("ACCEPTED"))
    refused = sum(n for k, n in cmd["results"].items() if not k.endswith("ACCEPTED"))
    timeouts = sum(cmd["timeouts"].values())
    print(f"\ncompanion demo: runway {sitl_summary['runway']}, wind {sitl_summary['wind_from_deg']:.0f}° at "
          f"{sitl_summary['wind_kt']:.0f} kt, {len(aircraft)} aircraft, {sitl_summary['sim_s']:.0f} s simulated\n")
    print("| aircraft | flown by | outcome | min separation | LoS < 0.2 km | NMAC |")
    print("|---|---|---|---|---|---|")
    for a in aircraft:
        who = "companion (MAVLink)" if a["controller"] == "mavlink" else a["controller"]
        sep = "-" if a["min_separation_m"] is None else f"{a['min_separation_m']:.0f} m"
        print(f"| {a['id']} | {who} | {a['outcome']} | {sep} | {a['los_s']} s | {a['nmac_s']} s |")
    crowd = own.get("crowd")
    if crowd:
        h = crowd["closest_horizontal_within_500ft_m"]
        print(f"\ncrowd of {sitl_summary['crowd_aircraft']} holding aircraft: the ownship came within "
              f"{crowd['closest_slant_m']:.0f} m (slant) of one"
              + (f", {h:.0f} m horizontally within 500 ft" if h is not None else "")
              + f"; NMAC {crowd.get('nmac_s', 0)} s")
        safe = safe and crowd.get("nmac_s", 0) == 0
    print(f"\ndecisions {comp_summary['decisions']} (p50 {comp_summary['decision_ms_p50']} ms, "
          f"p99 {comp_summary['decision_ms_p99']} ms; tick to targets p99 "
          f"{comp_summary.get('tick_to_targets_ms_p99')} ms; {comp_summary['fallbacks']} fallbacks), "
          f"commands {accepted} ACCEPTED / {refused} refused / {timeouts} unanswered, "
          f"failsafes {comp_summary['failsafes']}, go-arounds {comp_summary['go_arounds']}, "
          f"re-plans {comp_summary.get('replans', 0)}, escapes {comp_summary.get('escapes', 0)}, "
          f"companion CPU {comp_summary['cpu_percent']:.0f} % RSS {comp_summary['rss_mb']:.0f} MB")
    verdict = ("LANDED SAFELY" if safe else "TIMED OUT" if timed_out else
               "LANDED WITH A LOSS OF SEPARATION" if landed else f"NOT LANDED ({comp_summary['state']})")
    print(f"{verdict}; wall time {wall:.1f} s; outputs in {out}" + (f" (plot {plot.name})" if plot else ""))
    summary = {"landed": landed, "safe": safe, "verdict": verdict, "wall_s": round(wall, 1),
               "sim_s": sitl_summary["sim_s"], "runway": sitl_summary["runway"],
               "ownship": own, "min_separation_m": own["min_separation_m"], "los_s": own["los_s"],
               "nmac_s": own["nmac_s"], "companion": comp_summary,
               "traffic": [a for a in aircraft if a is not own],
               "plot": str(plot) if plot else None}
    (out / SUMMARY).write_text(json.dumps(summary, indent=2) + "\n")
    return 0 if safe else 1


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None
