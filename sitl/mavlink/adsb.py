"""ADS-B out of the world's aircraft, as an autopilot forwards it to a companion.

Each target is heard by the ownship's receiver about once a second; a
squitter can be lost (dropout), arrives `latency_s` late, and carries GNSS
position noise. Like ArduPilot's AP_ADSB the vehicle forwards its table at
`rate_hz` per target with `tslc` = seconds since that target was last
heard, and drops a target it has not heard for 5 s.
"""
from __future__ import annotations

import math
import zlib
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np

from companion.geo import LocalFrame, flat_displace

STALE_S = 5.0                 # ArduPilot's VEHICLE_TIMEOUT_MS
EMITTER_LIGHT = 1             # ADSB_EMITTER_TYPE_LIGHT (< 15500 lb)
SQUAWK_VFR = 1200


@dataclass(frozen=True, kw_only=True)   # built from a file section: by name only
class AdsbConfig:
    rate_hz: float = 1.0
    position_noise_m: float = 0.0     # 1-sigma, horizontal
    altitude_noise_m: float = 0.0
    latency_s: float = 0.0
    dropout: float = 0.0              # probability a squitter is not heard
    own_echo: bool = False            # the ownship itself heard too (TIS-B / ADS-R), as another address
    altitude: str = "geometric"       # what the reports carry: geometric (GNSS, above the ellipsoid) or
                                      # pressure (a transponder's, on 1013.25 hPa)


def echo_icao(ident: str) -> int:
    """The address an echo of an aircraft comes back with (a TIS-B track's, not its own)."""
    return icao_for(ident + "/echo")


@dataclass(frozen=True)
class TrafficReport:
    t: float
    lat: float                # deg
    lon: float
    alt: float                # m MSL (geometric)
    course: float             # rad over the ground
    groundspeed: float        # m/s
    climb: float              # m/s up


def icao_for(ident: str) -> int:
    """A stable 24-bit address for an aircraft without a configured one."""
    return 0xA00000 | (zlib.crc32(ident.encode()) & 0x0FFFFF)


def report_of(fdm, frame: LocalFrame, wind_en) -> TrafficReport:
    """What an aircraft's own ADS-B out says about it, from either FDM kind."""
    sample = getattr(fdm, "sample", None)
    if sample is not None:                                 # JSBSim: geodetic state
        return TrafficReport(sample.t, sample.lat, sample.lon, sample.alt, sample.course,
                             sample.groundspeed, sample.climb)
    s = fdm.state                                          # kinematic: local state
    lat, lon, alt = frame.to_geodetic(s.east, s.north, s.alt)
    ve, vn, vu = s.ground_velocity(wind_en)
    return TrafficReport(s.t, lat, lon, alt, math.atan2(ve, vn) % (2 * math.pi),
                         math.hypot(ve, vn), vu)


class AdsbReceiver:
    """The ownship's view of the other aircraft, updated every poll."""

    def __init__(self, config: AdsbConfig, rng: np.random.Generator):
        self.config = config
        self.rng = rng
        self._samples: dict[str, deque] = {}        # id -> (squitter time, truth latency_s before it)
        self._next_sample: dict[str, float] = {}    # id -> the squitter whose truth is taken next
        self._heard: dict[str, tuple[float, TrafficReport]] = {}
        self._next_squitter: dict[str, float] = {}

    def observe(self, t: float, ident: str, report: TrafficReport | Callable[[], TrafficReport]) -> None:
        """The aircraft `ident` at tick `t`: its report, or a function making
        it, called only at the ticks the receiver needs (the truth
        `latency_s` before each squitter: about once a second per target,
        which keeps a sky of a hundred aircraft cheap)."""
        period = 1.0 / self.config.rate_hz
        due = self._next_squitter.get(ident)
        if due is None:     # stagger targets so they do not all arrive together
            due = self._next_squitter[ident] = t + self.rng.uniform(0, period)
            self._next_sample[ident] = due
        samples = self._samples.setdefault(ident, deque())
        while t >= self._next_sample[ident] - self.config.latency_s - 1e-9:
            samples.append((self._next_sample[ident], report() if callable(report) else report))
            self._next_sample[ident] += period
        if t >= due:
            self._next_squitter[ident] = due + period
            while len(samples) > 1 and samples[1][0] <= due + 1e-9:
                samples.popleft()                 # squitters a slow tick skipped
            _, truth = samples.popleft()
            if self.rng.uniform() >= self.config.dropout:
                self._heard[ident] = (t, self._noisy(truth))

    def forget(self, ident: str) -> None:
        for table in (self._samples, self._next_sample, self._heard, self._next_squitter):
            table.pop(ident, None)

    def _noisy(self, r: TrafficReport) -> TrafficReport:
        c = self.config
        if c.position_noise_m <= 0 and c.altitude_noise_m <= 0:
            return r
        de, dn = self.rng.normal(0.0, c.position_noise_m, 2) if c.position_noise_m > 0 else (0.0, 0.0)
        dz = self.rng.normal(0.0, c.altitude_noise_m) if c.altitude_noise_m > 0 else 0.0
        lat, lon = flat_displace(r.lat, r.lon, float(de), float(dn))
        return TrafficReport(r.t, lat, lon, r.alt + dz, r.course, r.groundspeed, r.climb)

    def table(self, t: float) -> dict[str, tuple[float, TrafficReport]]:
        """Targets heard within the last 5 s: id -> (time heard, report)."""
        for ident in [i for i, (th, _) in self._heard.items() if t - th > STALE_S]:
            del self._heard[ident]
        return dict(self._heard)
