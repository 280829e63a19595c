"""The ADS-B traffic table: what the companion knows of the other aircraft.

Reports arrive as ADSB_VEHICLE, the way ArduPilot forwards its list (up to
25 targets at a few messages per second, so one target may refresh only
every 5 s, and the same report comes again on each pass, its `tslc` as it
arrived: a moving target's same position again is a repeat, whatever its
time) or straight from a 1-Hz receiver. Each is checked before it is believed:

* the ICAO address is a 24-bit number, and not our own;
* VALID_COORDS and VALID_ALTITUDE are set (without VALID_HEADING and
  VALID_VELOCITY the velocity is derived from successive reports);
* latitude, longitude, altitude and speeds are plausible for an aircraft
  in a terminal area, and within range of the ownship;
* it is fresh: heard `tslc` seconds ago, at most `stale_s` (5 s, as
  ArduPilot's AP_ADSB refuses older ones);
* it is consistent with its track: a report far from where the track
  predicts (a teleporting target) is refused, unless the next ones confirm
  it (then the track starts again from them).

Every refusal is counted by reason. A track last heard `drop_after_s` (10 s)
ago is dropped: ArduPilot forwards a target as rarely as every 5 s when its
list is long, and what it forwards may itself be up to 5 s old. A report's time is the receive time minus `tslc` (a whole number
of seconds, so its midpoint, `tslc` + 0.5). Between reports a track is
resampled at 1 Hz for the social model and extrapolated to the decision
time along its velocity.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from ..track import TrackHistory
from ..geo import LocalFrame
from ..types import Agent, AircraftState

ICAO_MAX = 0xFFFFFF
FLAG_COORDS, FLAG_ALTITUDE, FLAG_HEADING, FLAG_VELOCITY = 1, 2, 4, 8   # ADSB_FLAGS_VALID_*
FLAG_VERTICAL_VELOCITY = 128                                          # ADSB_FLAGS_VERTICAL_VELOCITY_VALID
REPEAT_WINDOW_S = 1.0     # a still target's same position this soon again: the same report forwarded again
STILL_MPS = 1.0           # slower than this, the same position again is news (a still target heard again)


@dataclass(frozen=True)
class TrafficConfig:
    nearest: int = 4                 # the planner considers this many nearest aircraft ...
    vertical_weight: float = 5.0     # ... nearest by hypot(horizontal, this x vertical): in a crowded sky
                                     # an overflight 1000 ft above is "1.5 km away" (NMAC's 500 ft : 100 ft)
    stale_s: float = 5.0             # a report heard longer ago than this (its tslc) is refused, as AP_ADSB does
    drop_after_s: float = 10.0       # a track last heard this long ago is dropped: ArduPilot may refresh
                                     # a target only every 5 s, and what it forwards may be 5 s old
    max_range_m: float = 15000.0     # farther: ignored
    max_tracks: int = 100            # the table's size; a farther new target is refused when full
    max_speed_mps: float = 150.0     # faster over the ground: implausible here
    max_climb_mps: float = 40.0
    min_alt_m: float = -500.0        # MSL
    max_alt_m: float = 15000.0
    jump_margin_m: float = 300.0     # a report this far beyond where its track predicts is a jump
    tslc_bias_s: float = 0.5         # tslc is floored to whole seconds: its midpoint
    own_icao: int | None = None
    # an echo of the ownship (TIS-B, ADS-R, a transponder not driven by the autopilot, a pre-programmed
    # ADSB_ICAO_ID = -1): this near it, flying as it flies, is refused as the ownship itself
    echo_horizontal_m: float = 100.0    # ... of where it was at the report's time, or up to ...
    echo_latency_s: float = 3.0         # ... this before it (the receiver's latency)
    echo_vertical_m: float = 30.0
    echo_speed_mps: float = 8.0
    ground_height_m: float = 30.0    # below this above the field and ...
    ground_speed_mps: float = 20.0   # ... slower than this: on the ground (rolling out, taxiing)


@dataclass(frozen=True)
class AdsbReport:
    """One ADSB_VEHICLE, in SI units (decoded by the link)."""
    icao: int
    callsign: str
    lat: float              # deg
    lon: float              # deg
    alt: float              # m (MSL: geometric, or pressure altitude on QNH)
    geometric: bool         # altitude_type GEOMETRIC
    course: float           # rad over the ground
    groundspeed: float      # m/s
    climb: float            # m/s up
    flags: int
    tslc: int               # s since the target was last heard
    emitter: int = 0
    reported_alt: float | None = None   # m as the message carried it, when `alt` was moved onto our datum

    @property
    def raw(self) -> tuple:
        """The report as it came (lat, lon, the altitude before the datum):
        what a copy re-sent later has unchanged, whatever the datum did since."""
        return (self.lat, self.lon, self.alt if self.reported_alt is None else self.reported_alt)


@dataclass
class Track:
    icao: int
    callsign: str
    t: float                # s (vehicle clock) the latest report describes
    position: np.ndarray    # (3,) east, north, alt MSL
    velocity: np.ndarray    # (3,) m/s over the ground, up
    raw: tuple              # (lat, lon, alt) of the latest report, to spot repeats
    velocity_known: bool = True        # from the report's velocity, or from two reports
    history: TrackHistory = field(default_factory=TrackHistory)
    turn_rate: float = 0.0
    reports: int = 1
    candidate: tuple | None = None    # a jump waiting to be confirmed: (t, position)

    @property
    def id(self) -> str:
        return f"{self.icao:06X}"

    def predict(self, t: float) -> np.ndarray:
        return self.position + self.velocity * (t - self.t)


@dataclass
class TrafficTable:
    frame: LocalFrame
    field_elevation: float
    config: TrafficConfig = TrafficConfig()
    tracks: dict[int, Track] = field(default_factory=dict)
    counts: Counter = field(default_factory=Counter)      # accepted / repeat / refusal reasons
    _echoes: dict = field(default_factory=dict)           # icao -> the latest report taken for the ownship's echo

    # -- reports in ---------------------------------------------------------------------
    def ingest(self, r: AdsbReport, t_rx: float, own_position=None, own_velocity=None, own_trail=None) -> str:
        """Take one report received at vehicle time `t_rx`; returns what became
        of it ("accepted", "repeat", "new", or the reason it was refused).
        `own_position` (east, north, alt) and `own_velocity` (east, north, up,
        m/s) are the ownship's now, `own_trail` (times, positions) where it
        has been in the last seconds: for the range and the echo checks."""
        why = self._check(r, t_rx)
        if why is None and self._echoes.get(r.icao) == r.raw:
            why = "own_echo"             # the same echo forwarded again, later (its tslc as it came)
        elif why is None and own_position is not None and own_velocity is not None and self._echo(
                r, t_rx - r.tslc - self.config.tslc_bias_s, own_position, own_velocity, own_trail):
            why = "own_echo"
            self._echoes[r.icao] = r.raw
        if why is None:
            why = self._merge(r, t_rx, own_position)
        self.counts[why] += 1
        return why

    def _check(self, r: AdsbReport, t_rx: float) -> str | None:
        c = self.config
        if not 0 < r.icao <= ICAO_MAX:
            return "bad_icao"
        if c.own_icao is not None and r.icao == c.own_icao:
            return "own_icao"
        if (r.flags & (FLAG_COORDS | FLAG_ALTITUDE)) != (FLAG_COORDS | FLAG_ALTITUDE):
            return "missing_flags"
        values = (r.lat, r.lon, r.alt, r.course, r.groundspeed, r.climb)
        if not all(math.isfinite(v) for v in values):
            return "not_finite"
        if not (-90 <= r.lat <= 90 and -180 <= r.lon <= 180) or (r.lat == 0 and r.lon == 0):
            return "bad_position"
        if not c.min_alt_m <= r.alt <= c.max_alt_m:
            return "bad_altitude"
        if r.groundspeed > c.max_speed_mps or abs(r.climb) > c.max_climb_mps:
            return "bad_velocity"
        if r.tslc > c.stale_s:
            return "stale"
        return None

    def _echo(self, r: AdsbReport, t: float, own_position, own_velocity, own_trail=None) -> bool:
        """Where the ownship was at the report's time `t` (or up to
        `echo_latency_s` before it: an echo is late by the receiver's latency),
        going where it went then: the ownship seen by its own receiver. An
        aircraft in trail seconds behind is not where the ownship was then,
        and no other aircraft flies inside 100 m of it."""
        c = self.config
        east, north, _ = self.frame.to_local(r.lat, r.lon, r.alt)
        if own_trail is not None and len(own_trail[0]) >= 2:
            times, pos = (np.asarray(x, dtype=float) for x in own_trail)
            window = (times >= t - c.echo_latency_s - 0.5) & (times <= t + 0.5)
        else:
            times, pos = np.array([t]), np.asarray([own_position], dtype=float)
            window = np.array([True])
        window &= np.abs(pos[:, 2] - r.alt) <= c.echo_vertical_m
        if not window.any():
            return False
        idx = np.flatnonzero(window)
        d = np.hypot(pos[idx, 0] - east, pos[idx, 1] - north)
        j = int(idx[int(np.argmin(d))])
        if float(d.min()) > c.echo_horizontal_m:
            return False
        if not (r.flags & FLAG_HEADING and r.flags & FLAG_VELOCITY):
            return True                  # no velocity to tell it apart: where the ownship was, it is ours
        if len(times) >= 2:              # the ownship's velocity then, from its track around that point
            a, b = max(j - 5, 0), min(j + 5, len(times) - 1)
            span = times[b] - times[a]
            v_own = (pos[b, :2] - pos[a, :2]) / span if span > 0 else np.asarray(own_velocity[:2], dtype=float)
        else:
            v_own = np.asarray(own_velocity[:2], dtype=float)
        ve, vn = r.groundspeed * math.sin(r.course), r.groundspeed * math.cos(r.course)
        return math.hypot(ve - v_own[0], vn - v_own[1]) <= c.echo_speed_mps

    def _merge(self, r: AdsbReport, t_rx: float, own_position) -> str:
        c = self.config
        t = t_rx - r.tslc - c.tslc_bias_s
        east, north, _ = self.frame.to_local(r.lat, r.lon, r.alt)
        pos = np.array([float(east), float(north), r.alt])
        if own_position is not None and math.hypot(*(pos[:2] - np.asarray(own_position)[:2])) > c.max_range_m:
            return "out_of_range"
        track = self.tracks.get(r.icao)
        raw = r.raw
        if track is not None and raw == track.raw:
            # ArduPilot re-sends the report it holds, tslc as it came (AP_ADSB counts age only on
            # arrival): a moving target's same position again is that old report, whatever its time
            speed = r.groundspeed if r.flags & FLAG_VELOCITY else float(np.hypot(*track.velocity[:2]))
            if speed >= STILL_MPS or t < track.t + REPEAT_WINDOW_S:
                return "repeat"
        velocity = self._velocity(r, track, t, pos)
        if track is None:
            if len(self.tracks) >= c.max_tracks and not self._make_room(pos, own_position):
                return "table_full"
            self.tracks[r.icao] = self._new(r, t, pos, velocity, raw)
            return "new"
        if t <= track.t:
            return "out_of_order"
        dt = t - track.t
        miss = float(np.hypot(*(pos[:2] - track.predict(t)[:2])))
        # a known velocity predicts well; an unknown one (no velocity flags yet) allows any speed
        allowed = c.jump_margin_m + (0.25 if track.velocity_known else 1.0) * c.max_speed_mps * dt
        if miss > allowed:
            cand = track.candidate
            if cand is not None and t > cand[0] and \
                    np.hypot(*(pos[:2] - cand[1][:2])) <= allowed + c.max_speed_mps * (t - cand[0]):
                self.tracks[r.icao] = self._new(r, t, pos, (pos - cand[1]) / (t - cand[0]), raw, True)
                return "restarted"        # two reports agree: the track was wrong, not them
            track.candidate = (t, pos)
            return "jump"
        if r.flags & FLAG_HEADING and r.flags & FLAG_VELOCITY:
            turn = math.remainder(r.course - math.atan2(track.velocity[0], track.velocity[1]), 2 * math.pi) / dt
            track.turn_rate = 0.5 * track.turn_rate + 0.5 * max(-0.5, min(0.5, turn))
        track.t, track.position, track.velocity, track.raw = t, pos, velocity, raw
        track.velocity_known = bool(r.flags & FLAG_HEADING and r.flags & FLAG_VELOCITY) or track.reports >= 1
        track.callsign = r.callsign or track.callsign
        track.candidate = None
        track.reports += 1
        track.history.add(t, pos)
        return "accepted"

    def _velocity(self, r: AdsbReport, track: Track | None, t: float, pos: np.ndarray) -> np.ndarray:
        if r.flags & FLAG_HEADING and r.flags & FLAG_VELOCITY:
            vu = r.climb if r.flags & FLAG_VERTICAL_VELOCITY else 0.0
            return np.array([r.groundspeed * math.sin(r.course), r.groundspeed * math.cos(r.course), vu])
        if track is not None and t > track.t:
            return (pos - track.position) / (t - track.t)
        return np.zeros(3)

    @staticmethod
    def _new(r: AdsbReport, t: float, pos, velocity, raw, known: bool | None = None) -> Track:
        if known is None:
            known = bool(r.flags & FLAG_HEADING and r.flags & FLAG_VELOCITY)
        tr = Track(r.icao, r.callsign, t, pos, np.asarray(velocity, dtype=float), raw, known)
        tr.history.add(t, pos)
        return tr

    def _make_room(self, pos, own_position) -> bool:
        """Full: a new target nearer than the farthest track takes its place."""
        if own_position is None:
            return False
        own = np.asarray(own_position)[:2]
        far = max(self.tracks.values(), key=lambda tr: np.hypot(*(tr.position[:2] - own)))
        if np.hypot(*(far.position[:2] - own)) <= np.hypot(*(pos[:2] - own)):
            return False
        del self.tracks[far.icao]
        self.counts["evicted"] += 1
        return True

    # -- the picture ------------------------------------------------------------------------
    def expire(self, now: float) -> list[str]:
        gone = [icao for icao, tr in self.tracks.items() if now - tr.t > self.config.drop_after_s]
        for icao in gone:
            del self.tracks[icao]
        self.counts["dropped_stale"] += len(gone)
        return [f"{i:06X}" for i in gone]

    def fresh(self, now: float) -> list[Track]:
        return [tr for tr in self.tracks.values() if now - tr.t <= self.config.drop_after_s]

    def nearest(self, now: float, own_position, k: int | None = None) -> list[tuple[Track, float]]:
        """(track, horizontal distance now), nearest first by the distance
        that weighs height (`vertical_weight`), at most k."""
        own = np.asarray(own_position, dtype=float)
        w = self.config.vertical_weight
        ranked = []
        for tr in self.fresh(now):
            d = tr.predict(now) - own
            h = float(np.hypot(d[0], d[1]))
            ranked.append((math.hypot(h, w * float(d[2])), h, tr))
        ranked.sort(key=lambda x: x[0])
        out = [(tr, h) for _, h, tr in ranked]
        return out[:k] if k is not None else out

    def agents(self, now: float, own_position, wind_en, goal: str, nearest: int | None = -1) -> list[Agent]:
        """The planner's agents: the state extrapolated to `now` (air-relative),
        the 1-Hz track ending there; airborne aircraft first, nearest first,
        at most `nearest` (default `config.nearest`, None: all), so that
        aircraft rolling out on the runway do not push a threat out of view."""
        k = self.config.nearest if nearest == -1 else nearest
        everyone = [self.agent(tr, now, wind_en, goal) for tr, _ in self.nearest(now, own_position)]
        everyone.sort(key=lambda a: not a.airborne)          # stable: nearest first within each
        return everyone if k is None else everyone[:k]

    def agent(self, tr: Track, now: float, wind_en, goal: str) -> Agent:
        p = tr.predict(now)
        ae, an = tr.velocity[0] - wind_en[0], tr.velocity[1] - wind_en[1]
        heading = math.atan2(ae, an) % (2 * math.pi) if math.hypot(ae, an) > 1.0 else \
            math.atan2(tr.velocity[0], tr.velocity[1]) % (2 * math.pi)
        airspeed = max(math.sqrt(ae * ae + an * an + tr.velocity[2] ** 2), 1.0)
        state = AircraftState(now, float(p[0]), float(p[1]), float(p[2]), heading, airspeed,
                              float(tr.velocity[2]), tr.turn_rate)
        on_ground = (p[2] - self.field_elevation < self.config.ground_height_m
                     and math.hypot(tr.velocity[0], tr.velocity[1]) < self.config.ground_speed_mps)
        return Agent(tr.id, state, goal, tr.history.resampled(now, p), airborne=not on_ground)
