"""Scenario files (params/scenarios/*.toml): who flies, from where, in what air.

A scenario names the airport and the aircraft type, the wind and turbulence,
the ADS-B receiver's imperfections, the duration, and one [[aircraft]] table
per aircraft: its spawn (in the air by bearing/distance/altitude from the
airport, or on a runway) and its controller:
  mavlink  an outside companion commands it over MAVLink (`url` or `port`)
  pattern  a rule-based pattern pilot (sitl.traffic.pilots)
  sorts    the SoRTS planner in-process (params/sorts.toml)
Every error names the file and the key.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from companion import units
from companion.aircraft import Performance
from companion.airspace.airport import Airport, load_airport
from companion.config import Section, load_toml, params_path, resolve
from companion.geo import wind_vector

from sitl.mavlink.adsb import AdsbConfig
from sitl.traffic.crowd import MAX_CROWD, CrowdConfig
from sitl.vehicle.aircraft_params import AircraftParams

CONTROLLERS = ("mavlink", "pattern", "sorts")
AUTOPILOTS = ("sitl", "arduplane")   # who flies a mavlink aircraft: sitl/'s guided autopilot or the ArduPlane firmware
TURBULENCE = ("none", "light", "moderate", "severe")
DEFAULT_SCENARIO = params_path("scenarios", "kbtp_arrival.toml")


@dataclass(frozen=True)
class Spawn:
    on_runway: str | None          # runway ident for a runway start, else None
    bearing: float = 0.0           # rad from the airport reference point
    distance: float = 0.0          # m
    altitude: float = 0.0          # m MSL
    heading: float = 0.0           # rad
    airspeed: float = 0.0          # m/s calibrated

    def position(self) -> tuple[float, float]:
        return self.distance * math.sin(self.bearing), self.distance * math.cos(self.bearing)


@dataclass(frozen=True)
class AircraftSpec:
    id: str
    controller: str
    spawn: Spawn
    url: str | None = None         # mavlink
    sysid: int = 1
    mode: str = "GUIDED"           # mavlink: the mode it starts in
    icao: int | None = None
    entry: str = "45"              # pattern: "45" or "straight_in"
    runway: str | None = None      # traffic: the runway it lands on (None: the one the wind favours)
    lockstep: bool = True          # mavlink: waited for in lockstep (false: a person or a ground station flies it)
    autopilot: str = "sitl"        # mavlink: sitl (the SITL's own) or arduplane (the ArduPlane SITL firmware)
    autopilot_path: str | None = None   # arduplane: the binary (None: $ARDUPLANE_SITL)


@dataclass(frozen=True)
class Scenario:
    name: str
    airport: Airport
    aircraft_params: AircraftParams
    duration_s: float
    seed: int
    wind_en: tuple[float, float]
    wind_from: float
    wind_speed: float
    turbulence: str
    adsb: AdsbConfig
    watchdog_s: float
    aircraft: tuple[AircraftSpec, ...]
    source: str
    signing_key: Path | None = None   # the endpoints sign and refuse unsigned or badly signed messages
    crowd: CrowdConfig = CrowdConfig()  # many aircraft holding around the field (sitl.traffic.crowd)
    firmware: str = "4.6"               # the ArduPlane release the SITL's endpoints copy (sitl.mavlink.endpoint)
    mis_restart: int = 0                # the endpoints' MIS_RESTART (1: AUTO always starts at item 1)
    qnh_hpa: float = units.STANDARD_HPA  # the day's sea-level pressure ([atmosphere])
    geoid_m: float = 0.0                # the geoid height: GNSS ellipsoid heights are MSL + this
    gps_loss: tuple[float, float] | None = None   # the endpoints' GPS lost (from s, for s): positions frozen
    runway_needed: float = 0.0          # m: the aircraft's landing at this field (shorter runways unused)

    @property
    def runway(self):
        return self.airport.active_runway(self.wind_en, self.runway_needed)


def load_scenario(path: str | Path = DEFAULT_SCENARIO, airport_file: str | Path | None = None) -> Scenario:
    """A scenario file; with `airport_file`, flown at that airport instead of
    its own: every air start keeps its bearing, distance and height above
    the field, the crowd its heights, and the runway in use follows from
    the new airport's runways and the wind."""
    path = Path(path)
    cfg = load_toml(path)
    name = cfg.string("name", path.stem)
    airport = load_airport(resolve(path, cfg.string("airport", "airports/kbtp.toml")))
    shift = 0.0                      # m: the new field's elevation above the scenario's own
    if airport_file is not None:
        home, airport = airport, load_airport(airport_file)
        shift = airport.field_elevation - home.field_elevation
        name = f"{name}@{airport.icao}"
    params = AircraftParams.load(resolve(path, cfg.string("aircraft_params", "aircraft/c172p.toml")))
    duration = cfg.number("duration_s", 900, min=1, max=24 * 3600)
    seed = cfg.integer("seed", 0, min=0)

    w = cfg.section("wind", required=False)
    wind_from = math.radians(w.number("from_deg", 0.0, min=0, max=360))
    wind_speed = units.kt_to_mps(w.number("speed_kt", 0.0, min=0, max=60))
    turbulence = w.string("turbulence", "none", choices=TURBULENCE)
    w.done()

    a = cfg.section("adsb", required=False)
    adsb = AdsbConfig(rate_hz=a.number("rate_hz", 1.0, min=0.1, max=10),
                      position_noise_m=a.number("position_noise_m", 0.0, min=0, max=1000),
                      altitude_noise_m=a.number("altitude_noise_m", 0.0, min=0, max=1000),
                      latency_s=a.number("latency_s", 0.0, min=0, max=10),
                      dropout=a.number("dropout", 0.0, min=0, max=0.95),
                      own_echo=a.boolean("own_echo", False),
                      altitude=a.string("altitude", "geometric", choices=("geometric", "pressure")))
    a.done()
    atm = cfg.section("atmosphere", required=False)
    qnh = atm.number("qnh_hpa", units.STANDARD_HPA, min=900, max=1100)
    geoid = atm.number("geoid_m", 0.0, min=-120, max=90)
    atm.done()
    c = cfg.section("crowd", required=False)
    crowd = CrowdConfig(aircraft=c.integer("aircraft", 0, min=0, max=MAX_CROWD),
                        inner_nm=c.number("inner_nm", 3.0, min=0, max=50),
                        outer_nm=c.number("outer_nm", 10.0, min=0.5, max=60),
                        altitude_ft=tuple(a + units.m_to_ft(shift)
                                          for a in c.range("altitude_ft", [4000, 8000], min=-1000)),
                        orbit_radius_m=c.number("orbit_radius_m", 1500, min=200, max=20000),
                        airspeed_kt=c.number("airspeed_kt", 100, min=40, max=500))
    if crowd.outer_nm <= crowd.inner_nm:
        raise c.error("outer_nm", f"must be more than inner_nm ({crowd.inner_nm:g}), got {crowd.outer_nm:g}")
    c.done()
    m = cfg.section("mavlink", required=False)
    watchdog = m.number("watchdog_s", 5.0, min=0, max=600)
    firmware = m.string("firmware", "4.6", choices=("4.5", "4.6"))
    mis_restart = m.integer("mis_restart", 0, min=0, max=1)
    loss = m.numbers("gps_loss_s", length=2) if m.has("gps_loss_s") else ()
    if loss and (loss[1] <= 0 or loss[0] < 0):
        raise m.error("gps_loss_s", f"expected [from_s, for_s] with from_s >= 0 and for_s > 0, got {list(loss)}")
    gps_loss = (float(loss[0]), float(loss[1])) if loss else None
    key_text = m.string("signing_key", "")
    signing_key = resolve(path, key_text) if key_text else None
    m.done()

    specs = []
    for i, s in enumerate(cfg.sections("aircraft")):
        specs.append(_aircraft(s, i, airport, params, shift))
        s.done()
    if not specs:
        raise cfg.error("aircraft", "a scenario needs at least one [[aircraft]]")
    ids = [s.id for s in specs]
    if len(set(ids)) != len(ids):
        raise cfg.error("aircraft", f"aircraft ids must be unique, got {ids}")
    endpoints = [(s.url, s.sysid) for s in specs if s.controller == "mavlink"]
    if len({u for u, _ in endpoints}) != len(endpoints):
        raise cfg.error("aircraft", "every mavlink aircraft needs its own url/port")
    cfg.done()
    needed = Performance.load(params.source).runway_needed(airport.field_elevation)
    airport.usable_runways(needed)        # refused now if the aircraft can land on none
    return Scenario(name, airport, params, duration, seed, wind_vector(wind_from, wind_speed),
                    wind_from, wind_speed, turbulence, adsb, watchdog, tuple(specs), str(path), signing_key,
                    crowd, firmware, mis_restart, qnh, geoid, gps_loss, needed)


def _aircraft(s: Section, index: int, airport: Airport, params: AircraftParams, shift: float = 0.0) -> AircraftSpec:
    ident = s.string("id", f"AC{index + 1}")
    if not ident or len(ident) > 8 or not ident.isalnum():
        raise s.error("id", f"must be 1-8 letters or digits (it is the ADS-B callsign), got {ident!r}")
    controller = s.string("controller", required=True, choices=CONTROLLERS)
    spawn = _spawn(s.section("spawn"), airport, params, shift)
    url, sysid, mode = None, s.integer("sysid", 1, min=1, max=255), s.string("mode", "GUIDED",
                                                                             choices=("GUIDED", "LOITER", "AUTO", "RTL"))
    if controller == "mavlink":
        if s.has("url") and s.has("port"):
            raise s.error("url", "give either url or port, not both")
        if s.has("url"):
            url = s.string("url")
            if ":" not in url:
                raise s.error("url", f"expected a pymavlink URL such as udpout:127.0.0.1:14550, got {url!r}")
        else:
            url = f"udpout:127.0.0.1:{s.integer('port', 14550, min=1, max=65535)}"
    elif s.has("url") or s.has("port"):
        raise s.error("url" if s.has("url") else "port", f"only a mavlink aircraft has a link (controller is {controller!r})")
    if controller != "mavlink" and spawn.on_runway is not None:
        raise s.error("spawn", f"a {controller} aircraft starts in the air (only mavlink aircraft may wait on the runway)")
    icao = s.icao("icao")
    entry = s.string("entry", "45", choices=("45", "straight_in"))
    runway = None
    if s.has("runway"):
        if controller == "mavlink":
            raise s.error("runway", "a mavlink aircraft's runway is its companion's choice")
        runway = s.string("runway")
        try:
            airport.runway(runway)
        except KeyError as exc:
            raise s.error("runway", exc.args[0]) from None
    lockstep = s.boolean("lockstep", True)
    if not lockstep and controller != "mavlink":
        raise s.error("lockstep", f"only a mavlink aircraft is waited for in lockstep (controller is {controller!r})")
    autopilot, binary = parse_autopilot(s.string("autopilot", "sitl"), lambda why: s.error("autopilot", why))
    if autopilot != "sitl" and controller != "mavlink":
        raise s.error("autopilot", f"only a mavlink aircraft is flown by another autopilot (controller is {controller!r})")
    if autopilot == "arduplane" and params.arduplane is None:
        raise s.error("autopilot", f"the aircraft file {params.source} has no [arduplane] section "
                      "(the firmware's parameter files)")
    return AircraftSpec(ident, controller, spawn, url, sysid, mode, icao, entry, runway, lockstep, autopilot, binary)


def parse_autopilot(text: str, error=ValueError) -> tuple[str, str | None]:
    """`sitl`, `arduplane` or `arduplane:PATH` -> (name, path or None)."""
    name, _, path = text.partition(":")
    if name not in AUTOPILOTS or (path and name != "arduplane") or (name == "arduplane" and ":" in text and not path):
        raise error(f"expected one of {', '.join(AUTOPILOTS)} or arduplane:PATH, got {text!r}")
    return name, path or None


def _spawn(s: Section, airport: Airport, params: AircraftParams, shift: float = 0.0) -> Spawn:
    if s.has("runway"):
        ident = s.string("runway")
        try:
            airport.runway(ident)
        except KeyError as exc:
            raise s.error("runway", exc.args[0]) from None
        s.done()
        return Spawn(ident)
    bearing = math.radians(s.number("bearing_deg", required=True, min=0, max=360))
    distance = units.nm_to_m(s.number("distance_nm", required=True, min=0, max=30))
    alt_ft = s.number("altitude_ft", required=True, min=-1000, max=18000)
    altitude = units.ft_to_m(alt_ft) + shift
    if altitude < airport.field_elevation + units.ft_to_m(300):
        raise s.error("altitude_ft", f"an air start must be >= 300 ft above the field "
                      f"({units.m_to_ft(airport.field_elevation):.0f} ft MSL), got {alt_ft:g}")
    toward = (bearing + math.pi) % (2 * math.pi)
    heading = math.radians(s.number("heading_deg", math.degrees(toward), min=0, max=360))
    lim = params.limits
    kt = s.number("airspeed_kt", units.mps_to_kt(lim.airspeed_cruise),
                  min=units.mps_to_kt(lim.airspeed_min), max=units.mps_to_kt(lim.airspeed_max))
    s.done()
    return Spawn(None, bearing, distance, altitude, heading, units.kt_to_mps(kt))

