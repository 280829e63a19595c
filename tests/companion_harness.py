"""Named companion flights, ArduPilot-autotest style: `sitl run` and
`companion run` as separate processes over loopback UDP (optionally through
a relay or MAVProxy), every wait on the vehicle's clock as the companion's
records report it, failure an exception saying what was not reached."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from companion.aircraft import response_for
from sitl_harness import ROOT, free_udp_port

TRAFFIC_FLAGS_OK = ("GUIDED_CHANGE_SPEED", "GUIDED_CHANGE_ALTITUDE", "GUIDED_CHANGE_HEADING")
SITL_GONE_S = 30.0     # the SITL ended this long ago and the companion still runs: it has nothing left to land


class FlightFailed(AssertionError):
    """A named flight did not reach what it had to."""


@dataclass
class Aircraft:
    id: str
    controller: str                      # pattern | sorts | mavlink (a person's: `person_url`)
    bearing_deg: float
    distance_nm: float
    altitude_ft: float
    airspeed_kt: float = 90.0
    heading_deg: float | None = None
    runway: str | None = None
    entry: str = "45"
    person_url: str | None = None        # mavlink: its endpoint, not waited for in lockstep, from LOITER

    def toml(self) -> str:
        text = f'\n[[aircraft]]\nid = "{self.id}"\ncontroller = "{self.controller}"\n'
        if self.person_url:
            text += f'url = "{self.person_url}"\nsysid = 2\nicao = "A2C4E6"\nmode = "LOITER"\nlockstep = false\n'
        if self.runway:
            text += f'runway = "{self.runway}"\n'
        if self.entry != "45":
            text += f'entry = "{self.entry}"\n'
        text += (f"[aircraft.spawn]\nbearing_deg = {self.bearing_deg}\ndistance_nm = {self.distance_nm}\n"
                 f"altitude_ft = {self.altitude_ft}\nairspeed_kt = {self.airspeed_kt}\n")
        if self.heading_deg is not None:
            text += f"heading_deg = {self.heading_deg}\n"
        return text


@dataclass
class Scenario:
    """The ownship (a companion flies it) and its traffic."""
    own_spawn: tuple[float, float, float] = (70.0, 5.0, 3000.0)     # bearing deg, distance nm, altitude ft
    own_mode: str = "GUIDED"
    own_airspeed_kt: float = 90.0
    own_heading_deg: float | None = None     # None: toward the airport
    traffic: list[Aircraft] = field(default_factory=list)
    wind: str = 'from_deg = 250\nspeed_kt = 8\nturbulence = "light"'
    adsb: str = "rate_hz = 1.0\nposition_noise_m = 5.0\naltitude_noise_m = 3.0\nlatency_s = 0.5\ndropout = 0.05"
    duration_s: float = 2400             # room for a go-around or two on a slow machine
    seed: int = 1
    crowd: str = ""                      # a [crowd] section's keys (sitl.traffic.crowd), "": none
    atmosphere: str = ""                 # an [atmosphere] section's keys (qnh_hpa, geoid_m), "": standard

    def write(self, path: Path, url: str) -> Path:
        b, d, alt = self.own_spawn
        text = (f'name = "{path.stem}"\nduration_s = {self.duration_s}\nseed = {self.seed}\n'
                f"[wind]\n{self.wind}\n[adsb]\n{self.adsb}\n"
                + (f"[crowd]\n{self.crowd}\n" if self.crowd else "")
                + (f"[atmosphere]\n{self.atmosphere}\n" if self.atmosphere else "") +
                f'[[aircraft]]\nid = "N172SC"\ncontroller = "mavlink"\nurl = "{url}"\nicao = "A1B2C3"\n'
                f'mode = "{self.own_mode}"\n'
                f"[aircraft.spawn]\nbearing_deg = {b}\ndistance_nm = {d}\naltitude_ft = {alt}\n"
                f"airspeed_kt = {self.own_airspeed_kt}\n"
                + (f"heading_deg = {self.own_heading_deg}\n" if self.own_heading_deg is not None else ""))
        for a in self.traffic:
            text += a.toml()
        path.write_text(text)
        return path


@dataclass
class Result:
    sitl: dict
    companion: dict
    records: list[dict]
    folder: Path

    @property
    def own(self) -> dict:
        return next(a for a in self.sitl["aircraft"] if a["controller"] == "mavlink")

    def states(self) -> list[str]:
        return [r["to"] for r in self.records if r["type"] == "state"]

    def of_type(self, kind: str) -> list[dict]:
        return [r for r in self.records if r["type"] == kind]

    def story(self) -> str:
        """What a failed flight's message needs to be understood from a CI log alone."""
        s, ml, fw = self.sitl, self.own.get("mavlink") or {}, self.own.get("firmware")
        if fw is not None:             # flown by the ArduPlane firmware: its gate and what it said
            gate = fw.get("lockstep") or {}
            link = (f"ArduPlane SITL (pid {fw['pid']}), lockstep released {gate.get('released')} rejoined "
                    f"{gate.get('rejoined')}; its last words: "
                    + " | ".join(text for _, text in fw["statustext"][-6:]))
        else:
            link = (f"lockstep released {ml.get('lockstep_released')} rejoined {ml.get('lockstep_rejoined')}, "
                    f"watchdog trips {ml.get('watchdog_trips')}")
        lines = [f"SITL: {s['sim_s']:.0f} of {s.get('duration_s')} s, ended by {s.get('ended_by')}, "
                 f"{s['clock']}, {s['wall_s']:.0f} s wall; " + link,
                 f"companion: stopped by {self.companion.get('stopped_by')}, decision p99 "
                 f"{self.companion.get('decision_ms_p99')} ms"]
        for r in self.records:
            if r["type"] in ("state", "failsafe", "mode") or (r["type"] == "event" and "go around" in r["what"]):
                lines.append("  " + " ".join(f"{k}={r[k]}" for k in ("t", "type", "from", "to", "by", "what",
                                                                       "active", "why") if k in r))
        return "\n".join(lines)

    def assert_landed_safely(self) -> None:
        own = self.own
        if own["outcome"] != "landed" or not self.companion["landed"]:
            raise FlightFailed(f"not landed: SITL says {own['outcome']}, companion {self.companion['state']} "
                               f"(states {self.states()})\n{self.story()}")
        crowd = own.get("crowd") or {}
        if crowd.get("nmac_s"):
            raise FlightFailed(f"an NMAC with the crowd: {crowd}")
        if own["los_s"] or own["nmac_s"]:
            raise FlightFailed(f"lost separation: {own['los_s']} s inside 0.2 km, {own['nmac_s']} s NMAC, "
                               f"closest {own['min_separation_m']} m")

    def assert_flew_to_landing(self, between: tuple[str, ...] = ()) -> None:
        """WAITING, FLYING, ..., LANDING, LANDED: in between only go-arounds
        (LANDING back to FLYING) and the states `between` names."""
        s = self.states()
        if s[:2] != ["WAITING", "FLYING"] or s[-2:] != ["LANDING", "LANDED"]:
            raise FlightFailed(f"states {s}: expected WAITING, FLYING ... LANDING, LANDED\n{self.story()}")
        odd = [x for x in s[2:-2] if x not in ("FLYING", "LANDING") + between]
        if odd:
            raise FlightFailed(f"states {s}: unexpected {odd}\n{self.story()}")
        missing = [x for x in between if x not in s]
        if missing:
            raise FlightFailed(f"states {s}: expected {missing} on the way\n{self.story()}")

    def assert_touchdown_on_the_runway(self, airport, within_m: float = 10.0, first_fraction: float = 1 / 3) -> None:
        """The first touchdown on the landing runway, within `within_m` of its
        centreline and in its first `first_fraction`."""
        td = self.own.get("touchdown")
        if td is None or td["runway"] != self.sitl["runway"]:
            raise FlightFailed(f"touchdown {td} not on runway {self.sitl['runway']}\n{self.story()}")
        rw = airport.runway(self.sitl["runway"])
        u, v = rw.to_runway(td["east_m"], td["north_m"])
        if abs(v) > within_m or not 0.0 <= u <= rw.length * first_fraction:
            raise FlightFailed(f"touchdown {u:.0f} m past the threshold of {rw.length:.0f} m, {v:+.1f} m off the "
                               f"centreline (wanted within {within_m:g} m, in the first "
                               f"{rw.length * first_fraction:.0f} m)\n{self.story()}")

    def touchdown_on_runway(self, airport) -> tuple[float, float]:
        """(metres past the threshold, metres off the centreline) of the touchdown."""
        td = self.own["touchdown"]
        u, v = airport.runway(self.sitl["runway"]).to_runway(td["east_m"], td["north_m"])
        return float(u), float(v)

    def assert_commands_acked(self, allow_refused: int = 0) -> None:
        results = self.companion["commands"]["results"]
        for name in TRAFFIC_FLAGS_OK:
            if results.get(f"{name} ACCEPTED", 0) < 10:
                raise FlightFailed(f"{name}: {results.get(f'{name} ACCEPTED', 0)} ACCEPTED ({results})")
        refused = sum(n for k, n in results.items() if not k.endswith("ACCEPTED"))
        if refused > allow_refused:
            raise FlightFailed(f"{refused} commands refused: {results}")


def read_records(folder: Path) -> list[dict]:
    path = folder / "decisions.jsonl"
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass                                    # the line being written
    return out


class Flight:
    """One flight: start the companion, then the SITL pointing at it
    (directly, or at `vehicle_port` where a relay or MAVProxy forwards)."""

    def __init__(self, tmp: Path, scenario: Scenario, costmap: Path, pace=("--fast", "--lockstep"),
                 config: Path | None = None, max_wall_s: float = 400.0, autopilot: str | None = None):
        """`max_wall_s`: the companion gives up after this much wall time (a guard
        against a hung flight, not a speed test; `finish` waits a little longer).
        `autopilot`: who flies the ownship (`sitl run --autopilot`), e.g.
        arduplane:PATH; None: the SITL's own."""
        self.tmp, self.scenario, self.costmap, self.pace, self.config = tmp, scenario, costmap, pace, config
        if autopilot:
            self.pace = (*self.pace, "--autopilot", autopilot)
        # the companion predicts the ownship as the firmware flies it, as `companion demo` has it do
        self.response = response_for(autopilot) if autopilot else None
        self.max_wall_s = max_wall_s
        self.companion_port = free_udp_port()
        self.vehicle_port = self.companion_port          # the SITL sends straight to the companion ...
        self.procs: list[subprocess.Popen] = []
        self.log_dir = tmp / "companion"

    def via(self, port: int) -> None:
        """... unless something in between listens on `port`."""
        self.vehicle_port = port

    def start(self, first: str = "companion", head_start_s: float = 0.0) -> None:
        """Both processes; `first` ("companion" or "sitl") is started
        `head_start_s` before the other."""
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        scen = self.scenario.write(self.tmp / "scenario.toml", f"udpout:127.0.0.1:{self.vehicle_port}")

        def sitl():
            self.sitl = subprocess.Popen([sys.executable, "-m", "sitl.cli", "run", "--scenario", str(scen),
                                          "--out", str(self.tmp / "sitl"), *self.pace], cwd=ROOT, env=env,
                                         stdout=(self.tmp / "sitl.out").open("w"), stderr=subprocess.STDOUT)
        order = (self._start_companion, sitl) if first == "companion" else (sitl, self._start_companion)
        order[0]()
        time.sleep(head_start_s)
        order[1]()
        self.procs = [self.companion, self.sitl]

    def _start_companion(self, out: str = "companion.out") -> None:
        cmd = [sys.executable, "-m", "companion.cli", "run", "--connect", f"udpin:127.0.0.1:{self.companion_port}",
               "--log-dir", str(self.log_dir), "--exit-when-landed", "--max-wall", f"{self.max_wall_s:g}",
               "--costmap", str(self.costmap)]
        if self.config:
            cmd += ["--config", str(self.config)]
        if self.response:
            cmd += ["--response", self.response]
        self.companion = subprocess.Popen(cmd, cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                          stdout=(self.tmp / out).open("w"), stderr=subprocess.STDOUT)

    def restart_companion(self, log_dir: Path) -> None:
        """Another companion process on the same link (the first one killed),
        logging in `log_dir` (a sibling of the first: where it looks for the
        flight it picks up)."""
        self.log_dir = log_dir
        self._start_companion("companion2.out")
        self.procs.append(self.companion)

    def records(self) -> list[dict]:
        return read_records(self.log_dir)

    def vehicle_time(self) -> float:
        ts = [r["t"] for r in self.records() if isinstance(r.get("t"), (int, float))]
        return max(ts) if ts else 0.0

    def wait_for(self, what: str, cond, timeout: float = 240.0) -> dict:
        """The first record `cond` accepts, waiting on the companion's records."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for r in self.records():
                if cond(r):
                    return r
            if self.companion.poll() is not None:
                break
            time.sleep(0.05)
        raise FlightFailed(f"never reached: {what} (vehicle clock at {self.vehicle_time():.0f} s)\n"
                           + self.tail())

    def wait_vehicle_time(self, t: float, timeout: float = 240.0) -> None:
        self.wait_for(f"vehicle time {t:.0f} s", lambda r: isinstance(r.get("t"), (int, float)) and r["t"] >= t,
                      timeout)

    def tail(self) -> str:
        out = []
        for name in ("companion.out", "companion2.out", "sitl.out"):
            p = self.tmp / name
            if p.exists():
                out.append(f"--- {name}:\n" + "\n".join(p.read_text().splitlines()[-12:]))
        return "\n".join(out)

    def finish(self, timeout: float | None = None) -> Result:
        """Wait for the companion to end (landed, or its wall limit; or
        SITL_GONE_S after the SITL ended: nothing is left to land), stop the
        SITL, and read both summaries."""
        end = time.monotonic() + (timeout if timeout is not None else self.max_wall_s + 30.0)
        sitl_ended = None
        while self.companion.poll() is None and time.monotonic() < end:
            if sitl_ended is None and self.sitl.poll() is not None:
                sitl_ended = time.monotonic()
            if sitl_ended is not None and time.monotonic() - sitl_ended > SITL_GONE_S:
                break
            time.sleep(0.1)
        if self.companion.poll() is None:
            self.companion.terminate()
            self.companion.wait(30)
        self.stop()
        try:
            sitl = json.loads((self.tmp / "sitl" / "summary.json").read_text())
            comp = json.loads((self.log_dir / "summary.json").read_text())
        except FileNotFoundError as exc:
            raise FlightFailed(f"no summary: {exc}\n" + self.tail()) from None
        return Result(sitl, comp, self.records(), self.log_dir)

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
        for p in self.procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
