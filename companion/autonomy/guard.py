"""Safety between decisions: a 1-Hz conformance and conflict monitor.

The planner decides every 20 s and checks nothing in between; aircraft do
not always fly what it predicted (the ownship's own response, a neighbour
that did not turn). Every vehicle second the guard

* follows the ownship against the primitive it is flying (how far it is
  from where that primitive's rollout put it by now: conformance), and
* probes for conflict: the ownship along its primitive (from where it is
  now, then straight on) against every airborne neighbour at constant
  velocity over the next `horizon_s`, inside the planner's separation
  volume (state-based, as DAIDALUS and ArduPilot's AP_Avoidance probe).

An alarm (`check`) asks the pilot to re-plan at once (an event-triggered
decision): a loss predicted within `act_within_s`, or within the horizon
when the plan did not foresee it (a neighbour not in conflict when the
decision was made) or the ownship has left its primitive's track. If the
new plan still loses separation within `escape_within_s`, the last resort
is `escape`: the flyable primitive that keeps the largest separation from
everyone, chosen for separation alone.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..kinematics import arc_offsets, body_to_local
from ..sorts import GuardParams, PrimitiveSet
from ..rules.separation import SeparationVolume
from ..types import AircraftState


STANDARD_RATE = math.radians(3.0)   # rad/s: the fastest turn a neighbour is predicted to keep up
TURNING = math.radians(0.5)         # rad/s: slower than this, a neighbour flies straight
ESCAPE_TIE_M = 25.0         # escapes this close in separation are as good: prefer level, gentle ones


@dataclass(frozen=True)
class Conflict:
    who: str                 # the neighbour
    in_s: float              # predicted loss of separation this many seconds from now
    distance_m: float        # horizontal distance now


@dataclass(frozen=True)
class Alarm:
    conflict: Conflict
    why: str


class SeparationGuard:
    def __init__(self, rules: GuardParams, volume: SeparationVolume, primitives: PrimitiveSet,
                 field_elevation: float):
        self.rules = rules
        self.volume = volume
        self.prims = primitives
        self.field = field_elevation
        self.times = np.arange(0.0, rules.horizon_s + 1e-9, 1.0)        # probe samples, 1 Hz
        self._action: int | None = None
        self._track: np.ndarray | None = None       # the plan: the primitive's track from its start
        self._t0 = 0.0
        self._foreseen: set[str] = set()
        self._last_tracks: tuple | None = None

    # -- the plan -------------------------------------------------------------------------
    def planned(self, t: float, own: AircraftState, action: int, others, wind_en) -> None:
        """A decision: remember its primitive's track, and the conflicts it
        accepted (the planner predicted those neighbours would not be there)."""
        self._action, self._t0 = int(action), t
        self._track = self.tracks(own, wind_en)[self._action]
        self._foreseen = {c.who for c in self._conflicts(self._track, others, wind_en)}

    def deviation(self, t: float, own: AircraftState) -> float | None:
        """How far the ownship is from where its primitive put it by now (m)."""
        if self._track is None:
            return None
        k = int(round(t - self._t0))
        if not 0 <= k < len(self._track):
            return None
        p = self._track[k]
        return math.hypot(own.east - p[0], own.north - p[1])

    # -- every second -----------------------------------------------------------------------
    def check(self, t: float, own: AircraftState, others, wind_en) -> Alarm | None:
        """A reason to re-plan now, or None."""
        if self._action is None:
            return None
        c = self.first_conflict(own, self._action, others, wind_en)
        if c is None:
            return None
        if c.in_s <= self.rules.act_within_s:
            return Alarm(c, f"separation from {c.who} lost in {c.in_s:.0f} s")
        if c.who not in self._foreseen:
            return Alarm(c, f"{c.who} off the plan: separation lost in {c.in_s:.0f} s")
        dev = self.deviation(t, own)
        if dev is not None and dev > self.rules.own_deviation_m:
            return Alarm(c, f"off the primitive by {dev:.0f} m: separation from {c.who} lost in {c.in_s:.0f} s")
        return None

    def first_conflict(self, own: AircraftState, action: int, others, wind_en) -> Conflict | None:
        """The soonest predicted loss flying `action` from `own` (None: clear)."""
        found = self._conflicts(self.track(own, int(action), wind_en), others, wind_en)
        return min(found, key=lambda c: c.in_s) if found else None

    def escape(self, own: AircraftState, others, wind_en, floor_alt: float,
               min_climb: float | None = None) -> tuple[int, float]:
        """The flyable primitive that keeps the largest smallest separation from
        every neighbour over the horizon (and above `floor_alt`; with
        `min_climb`, among those climbing at least that: an escape from a
        climb-out must not level off low); with it, that separation (m)."""
        tracks = self.tracks(own, wind_en)
        neighbours = self._neighbours(others, wind_en)
        worst = np.full(len(tracks), np.inf)
        for _, track in neighbours:
            d = np.hypot(tracks[:, :, 0] - track[None, :, 0], tracks[:, :, 1] - track[None, :, 1])
            if math.isfinite(self.volume.vertical):
                clear_v = np.abs(tracks[:, :, 2] - track[None, :, 2]) >= self.volume.vertical
                d = np.where(clear_v, np.inf, d)
            worst = np.minimum(worst, d.min(axis=1))
        ok = self.prims.flyable & (tracks[:, :, 2].min(axis=1) >= floor_alt)
        if min_climb is not None and (ok & (self.prims.climb_rate >= min_climb - 1e-9)).any():
            ok &= self.prims.climb_rate >= min_climb - 1e-9
        if not ok.any():
            ok = self.prims.flyable
        score = np.where(ok, worst, -np.inf)
        top = score.max()
        # near-equals (the volume is often horizontal only, and climbs hardly change the track):
        # the least climb or descent, then the gentlest bank
        near = np.flatnonzero(score >= top - ESCAPE_TIE_M) if np.isfinite(top) else np.flatnonzero(score == top)
        best = int(min(near, key=lambda a: (abs(self.prims.climb_rate[a]), abs(self.prims.bank[a]), -score[a])))
        return best, float(worst[best])

    # -- pieces -------------------------------------------------------------------------------
    def tracks(self, own: AircraftState, wind_en) -> np.ndarray:
        """Every primitive from `own` at 1 Hz over the horizon (A, H+1, 3): the
        aircraft's rollout for the primitive's duration, straight on after.
        The last one is kept: a second that alarms asks for it up to three times."""
        out = self._held(own, wind_en)
        if out is None:
            out = self._tracks(own, wind_en)
            self._last_tracks = ((own, tuple(wind_en)), out)
        return out

    def _held(self, own: AircraftState, wind_en) -> np.ndarray | None:
        """The whole set's tracks kept from the last call, if from this state and wind."""
        if self._last_tracks is not None and self._last_tracks[0] == (own, tuple(wind_en)):
            return self._last_tracks[1]
        return None

    def track(self, own: AircraftState, action: int, wind_en) -> np.ndarray:
        """One primitive's row of `tracks` (H+1, 3), rolled out alone unless the
        whole set is at hand: the check every second needs only the one flown."""
        held = self._held(own, wind_en)
        return held[action] if held is not None else self._tracks(own, wind_en, np.array([action]))[0]

    def _tracks(self, own: AircraftState, wind_en, actions: np.ndarray | None = None) -> np.ndarray:
        pos, hdg = self.prims.rollout_state(own, wind_en, actions)
        rollout_t = np.concatenate([[0.0], self.prims.times])
        n = len(self.times)
        out = np.empty((pos.shape[0], n, 3))
        inside = self.times <= rollout_t[-1] + 1e-9
        idx = np.searchsorted(rollout_t, self.times[inside] - 1e-9)
        out[:, inside] = pos[:, idx]
        if (~inside).any():
            dt = self.times[~inside] - rollout_t[-1]
            rows = slice(None) if actions is None else actions
            vh = self.prims.horizontal_speed[rows][:, None]
            end_h = hdg[:, -1][:, None]
            out[:, ~inside, 0] = pos[:, -1:, 0] + (vh * np.sin(end_h) + wind_en[0]) * dt
            out[:, ~inside, 1] = pos[:, -1:, 1] + (vh * np.cos(end_h) + wind_en[1]) * dt
            out[:, ~inside, 2] = pos[:, -1:, 2] + self.prims.climb_rate[rows][:, None] * dt
        return out

    def _neighbours(self, others, wind_en) -> list[tuple[str, np.ndarray]]:
        """Each airborne neighbour's predicted tracks (H+1, 3): at constant
        velocity and, when it is turning, also carrying on its turn (at most
        standard rate, for at most half a circle): a pattern turn seen as a
        straight line would show a conflict too late."""
        out = []
        for a in others:
            s = a.state
            if not a.airborne or s.alt - self.field < self.rules.ignore_below_m:
                continue
            v = s.ground_velocity(wind_en)
            out.append((a.id, s.position[None, :] + self.times[:, None] * v[None, :]))
            omega = max(-STANDARD_RATE, min(STANDARD_RATE, s.turn_rate))
            if abs(omega) > TURNING:
                out.append((a.id, self._turning(s, omega, wind_en)))
        return out

    def _turning(self, s: AircraftState, omega: float, wind_en) -> np.ndarray:
        t = np.minimum(self.times, math.pi / abs(omega))           # half a circle, then straight on
        vh = s.horizontal_speed
        de, dn = body_to_local(s.heading, *arc_offsets(vh, omega, t))
        h = s.heading + omega * t
        after = self.times - t                                      # straight on past the half circle
        e = s.east + de + vh * np.sin(h) * after + wind_en[0] * self.times
        n = s.north + dn + vh * np.cos(h) * after + wind_en[1] * self.times
        return np.stack([e, n, s.alt + s.climb_rate * self.times], axis=1)

    def _conflicts(self, track: np.ndarray, others, wind_en) -> list[Conflict]:
        out = []
        for ident, other in self._neighbours(others, wind_en):
            d = np.hypot(track[:, 0] - other[:, 0], track[:, 1] - other[:, 1])
            inside = d < self.volume.horizontal
            if math.isfinite(self.volume.vertical):
                inside &= np.abs(track[:, 2] - other[:, 2]) < self.volume.vertical
            if inside.any():
                out.append(Conflict(ident, float(self.times[int(np.argmax(inside))]), float(d[0])))
        return out

