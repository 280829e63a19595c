"""The motion-primitive action space (paper: 252 primitives of 20 s).

A primitive holds airspeed V, bank phi and climb rate w for its duration.
Dynamics are the coordinated turn (companion.kinematics): horizontal speed
V_h = sqrt(V^2 - w^2) (airspeed is the 3-D speed), turn rate
omega = g*tan(phi)/V_h. Positive bank turns right. Unlike the reference
code's stored library (t_k = 20k/19 s, 197 ft/min per m/s) we sample at a
fixed interval and use the exact 196.85 ft/min per m/s.

Everything is vectorised: `rollout` returns all primitives for a batch of
start states in one call.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .. import units
from ..aircraft import Performance, Response
from ..config import Section, load_toml, params_path
from ..kinematics import arc_offsets, body_to_local, turn_rate
from ..types import AircraftState, GuidedTargets
from ..units import G

DEFAULT_SORTS_PARAMS = params_path("sorts.toml")


@dataclass(frozen=True)
class PrimitiveSet:
    airspeed: np.ndarray      # (A,) m/s
    bank: np.ndarray          # (A,) rad
    climb_rate: np.ndarray    # (A,) m/s
    duration: float           # s
    times: np.ndarray         # (T,) sample times in (0, duration]
    response: Response | None = None      # an aircraft's lags (None: the ideal, instant kinematic model)
    flyable: np.ndarray | None = None     # (A,) bool: within the aircraft's envelope (None: all)

    def __post_init__(self):
        object.__setattr__(self, "_cache", {})
        if self.flyable is None:
            object.__setattr__(self, "flyable", np.ones(len(self.airspeed), dtype=bool))
        vh = np.sqrt(self.airspeed ** 2 - self.climb_rate ** 2)
        omega = turn_rate(vh, self.bank)
        fwd, right = arc_offsets(vh[:, None], omega[:, None], self.times[None, :])
        _, family_first, family = np.unique(self.horizontal_family(np.arange(len(self.airspeed))),
                                            return_index=True, return_inverse=True)
        for name, value in (("horizontal_speed", vh), ("turn_rate", omega), ("forward", fwd),
                            ("right", right), ("up", self.climb_rate[:, None] * self.times[None, :]),
                            ("dheading", omega[:, None] * self.times[None, :]),
                            ("family", family.astype(int)),
                            ("family_first", family_first.astype(int))):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    # derived in __post_init__
    horizontal_speed: np.ndarray = field(init=False, repr=False)   # (A,)
    turn_rate: np.ndarray = field(init=False, repr=False)          # (A,) rad/s
    forward: np.ndarray = field(init=False, repr=False)            # (A, T) body-frame offset (m)
    right: np.ndarray = field(init=False, repr=False)              # (A, T)
    up: np.ndarray = field(init=False, repr=False)                 # (A, T)
    dheading: np.ndarray = field(init=False, repr=False)           # (A, T) rad
    family: np.ndarray = field(init=False, repr=False)             # (A,) horizontal family 0..F-1
    family_first: np.ndarray = field(init=False, repr=False)       # (F,) one primitive per family

    @property
    def size(self) -> int:
        return len(self.airspeed)

    @property
    def mirror(self) -> np.ndarray:
        """(A,) each primitive's mirror image: the same airspeed and climb rate
        at the opposite bank (a left turn for a right one). Raises where the
        set's banks are not symmetric: the runway-frame social model mirrors
        right-hand patterns into left-hand ones and needs every image."""
        if "mirror" not in self._cache:
            key = {(round(float(v), 4), round(float(b), 5), round(float(w), 4)): i
                   for i, (v, b, w) in enumerate(zip(self.airspeed, self.bank, self.climb_rate, strict=True))}
            try:
                out = np.array([key[(round(float(v), 4), round(float(-b), 5) + 0.0, round(float(w), 4))]
                                for v, b, w in zip(self.airspeed, self.bank, self.climb_rate, strict=True)])
            except KeyError:
                raise ValueError(f"the primitive set's banks {sorted(set(np.round(np.degrees(self.bank), 1)))} "
                                 "deg are not symmetric: every bank needs its opposite") from None
            out.setflags(write=False)
            self._cache["mirror"] = out
        return self._cache["mirror"]

    def horizontal_family(self, actions: np.ndarray) -> np.ndarray:
        """Primitives that share airspeed and bank (they differ only in climb
        and nearly coincide horizontally) get the same family number."""
        key = np.round(self.airspeed[actions], 3) * 1000.0 + np.round(self.bank[actions], 4)
        return key

    @staticmethod
    def from_section(sec: Section) -> "PrimitiveSet":
        speeds = sec.numbers("airspeeds_kt", required=True)
        banks = sec.numbers("banks_deg", required=True)
        climbs = sec.numbers("climb_rates_fpm", required=True)
        duration = sec.number("duration_s", required=True, min=1.0)
        interval = sec.number("sample_interval_s", required=True, min=0.05)
        if any(s <= 0 for s in speeds):
            raise sec.error("airspeeds_kt", f"airspeeds must be positive, got {list(speeds)}")
        if any(abs(b) >= 60 for b in banks):
            raise sec.error("banks_deg", f"banks must be within +-60 deg, got {list(banks)}")
        if max(abs(c) for c in climbs) >= min(speeds) * units.KT_MPS / units.FPM_MPS:
            raise sec.error("climb_rates_fpm", "a climb rate exceeds the slowest airspeed")
        steps = duration / interval
        if abs(steps - round(steps)) > 1e-9:
            raise sec.error("sample_interval_s", f"must divide duration_s ({duration}) evenly")
        sec.done()
        # index = (speed * banks + bank) * climbs + climb: the climb varies fastest
        v, b, c = np.meshgrid(units.kt_to_mps(np.array(speeds)), np.deg2rad(np.array(banks)),
                              units.fpm_to_mps(np.array(climbs)), indexing="ij")
        times = interval * np.arange(1, int(round(steps)) + 1)
        return PrimitiveSet(v.ravel(), b.ravel(), c.ravel(), duration, times)

    def for_aircraft(self, performance: Performance) -> "PrimitiveSet":
        """The same primitives for a type: only those in its envelope flyable,
        and rollouts that include its response (the learned social model's
        action space stays the same 252)."""
        mask = performance.can_fly(self.airspeed, self.climb_rate, self.bank)
        return replace(self, response=performance.response, flyable=np.asarray(mask, dtype=bool))

    @staticmethod
    def load(path: str | Path = DEFAULT_SORTS_PARAMS) -> "PrimitiveSet":
        cfg = load_toml(path)
        return PrimitiveSet.from_section(cfg.section("primitives"))

    # -- motion ---------------------------------------------------------------
    def rollout(self, east, north, alt, heading, wind_en=(0.0, 0.0)):
        """All primitives from a batch of B start states.

        Returns positions (B, A, T+1, 3) with sample 0 the start point, and
        headings (B, A, T+1). Inputs are scalars or (B,) arrays."""
        east, north, alt, heading = (np.atleast_1d(np.asarray(x, dtype=float))
                                     for x in (east, north, alt, heading))
        h = heading[:, None, None]
        de, dn = body_to_local(h, self.forward[None], self.right[None])
        t = self.times[None, None, :]
        b, a, n = len(east), self.size, len(self.times)
        pos = np.empty((b, a, n + 1, 3))
        pos[:, :, 0, 0] = east[:, None]
        pos[:, :, 0, 1] = north[:, None]
        pos[:, :, 0, 2] = alt[:, None]
        pos[:, :, 1:, 0] = east[:, None, None] + de + wind_en[0] * t
        pos[:, :, 1:, 1] = north[:, None, None] + dn + wind_en[1] * t
        pos[:, :, 1:, 2] = alt[:, None, None] + self.up[None]
        hdg = np.empty((b, a, n + 1))
        hdg[:, :, 0] = heading[:, None]
        hdg[:, :, 1:] = heading[:, None, None] + self.dheading[None]
        return pos, hdg

    def rollout_state(self, s: AircraftState, wind_en=(0.0, 0.0), actions: np.ndarray | None = None):
        """All primitives (or only `actions`, an index array) from one aircraft
        state: positions (A, T+1, 3) and headings (A, T+1). With a response,
        each primitive's bank, airspeed and climb rate go from the state's
        toward the primitive's with the aircraft's lags (a state at the end of
        a primitive, as in the tree, is looked up in a cache; any other is
        integrated afresh, for the primitives asked for only: every value is
        the one the whole set's rollout gives, element for element)."""
        if self.response is None:
            pos, hdg = self.rollout(s.east, s.north, s.alt, s.heading, wind_en)
            return (pos[0], hdg[0]) if actions is None else (pos[0, actions], hdg[0, actions])
        fwd, right, up, dh = self._response_offsets(s, actions)
        de, dn = body_to_local(s.heading, fwd, right)
        t = self.times[None, :]
        a, n = fwd.shape[0], len(self.times)
        pos = np.empty((a, n + 1, 3))
        pos[:, 0] = s.position
        pos[:, 1:, 0] = s.east + de + wind_en[0] * t
        pos[:, 1:, 1] = s.north + dn + wind_en[1] * t
        pos[:, 1:, 2] = s.alt + up
        hdg = np.empty((a, n + 1))
        hdg[:, 0] = s.heading
        hdg[:, 1:] = s.heading + dh
        return pos, hdg

    def _response_offsets(self, s: AircraftState, actions: np.ndarray | None = None):
        """Body-frame (forward, right, up, dheading) (A, T) from a start with
        the state's airspeed, turn rate and climb rate."""
        key = (round(s.airspeed, 6), round(s.turn_rate, 8), round(s.climb_rate, 6))
        hit = self._cache.get(key)
        if hit is not None:
            return hit if actions is None else tuple(x[actions] for x in hit)
        if actions is not None:
            return self._integrate(s.airspeed, s.turn_rate, s.climb_rate, actions)
        hit = self._integrate(s.airspeed, s.turn_rate, s.climb_rate)
        if self._is_steady(key) and len(self._cache) < 2048:
            self._cache[key] = hit
        return hit

    def _is_steady(self, key) -> bool:
        """The end of one of the primitives (the tree's states): worth caching."""
        if not hasattr(self, "_steady_keys"):
            keys = {(round(float(v), 6), round(float(w), 8), round(float(c), 6))
                    for v, w, c in zip(self.airspeed, self.turn_rate, self.climb_rate, strict=True)}
            object.__setattr__(self, "_steady_keys", keys)
        return key in self._steady_keys

    def _integrate(self, v0: float, omega0: float, w0: float, actions: np.ndarray | None = None):
        rows = slice(None) if actions is None else actions
        r = self.response
        dt = r.substep_s
        steps = int(round(self.duration / dt))
        tm = dt * (np.arange(steps) + 0.5)                      # mid-substep times
        lag = lambda tau: np.exp(-tm / tau)[None, :] if tau > 0 else np.zeros((1, steps))  # noqa: E731
        vh0 = math.sqrt(max(v0 * v0 - w0 * w0, 1.0))
        bank0 = math.atan(omega0 * vh0 / G)
        airspeed, climb_rate, bank = (x[rows][:, None] for x in (self.airspeed, self.climb_rate, self.bank))
        v = airspeed + (v0 - airspeed) * lag(r.speed_tau_s)
        w = climb_rate + (w0 - climb_rate) * lag(r.climb_tau_s)
        bank = bank + (bank0 - bank) * lag(r.bank_tau_s)
        vh = np.sqrt(np.maximum(v * v - w * w, 1.0))
        omega = G * np.tan(bank) / vh
        psi_end = np.cumsum(omega * dt, axis=1)
        psi_mid = psi_end - 0.5 * omega * dt
        fwd = np.cumsum(vh * np.cos(psi_mid) * dt, axis=1)
        right = np.cumsum(vh * np.sin(psi_mid) * dt, axis=1)
        up = np.cumsum(w * dt, axis=1)
        pick = np.round(self.times / dt).astype(int) - 1       # the substep ending at each sample
        out = tuple(np.ascontiguousarray(x[:, pick]) for x in (fwd, right, up, psi_end))
        for x in out:
            x.setflags(write=False)
        return out

    def rollout_motion(self, state: AircraftState, wind_en=(0.0, 0.0)) -> np.ndarray:
        """The track (T+1, 3) of holding a state's own speed, turn rate and
        climb rate for one primitive duration (the constant-velocity /
        constant-turn prediction)."""
        vh = state.horizontal_speed
        fwd, right = arc_offsets(vh, state.turn_rate, self.times)
        de, dn = body_to_local(state.heading, fwd, right)
        out = np.empty((len(self.times) + 1, 3))
        out[0] = state.position
        out[1:, 0] = state.east + de + wind_en[0] * self.times
        out[1:, 1] = state.north + dn + wind_en[1] * self.times
        out[1:, 2] = state.alt + state.climb_rate * self.times
        return out

    def end_state(self, action: int, start: AircraftState, wind_en=(0.0, 0.0)) -> AircraftState:
        pos, hdg = self.rollout_state(start, wind_en)
        p = pos[action, -1]
        return AircraftState(start.t + self.duration, float(p[0]), float(p[1]), float(p[2]),
                             float(hdg[action, -1] % (2 * math.pi)),
                             float(self.airspeed[action]), float(self.climb_rate[action]),
                             float(self.turn_rate[action]))

    # -- naming -----------------------------------------------------------------
    def describe(self, action: int) -> dict:
        return {"index": int(action),
                "airspeed_kt": round(float(units.mps_to_kt(self.airspeed[action])), 1),
                "bank_deg": round(math.degrees(float(self.bank[action])), 1),
                "climb_rate_fpm": round(float(units.mps_to_fpm(self.climb_rate[action])), 0)}

    def nearest(self, airspeed: float, bank: float, climb_rate: float) -> int:
        """Index of the primitive closest to a (V, phi, w) command."""
        dv = (self.airspeed - airspeed) / units.kt_to_mps(20.0)
        db = (self.bank - bank) / math.radians(5.0)
        dc = (self.climb_rate - climb_rate) / units.fpm_to_mps(250.0)
        return int(np.argmin(dv * dv + db * db + dc * dc))


class PrimitiveExecutor:
    """Turns the primitive being flown into guided targets for an autopilot.

    The heading target is led along the primitive's heading profile by
    `lead_s` seconds (so a 30-degree-bank turn of more than 180 degrees is
    turned the right way), with the lateral-acceleration limit g*tan(phi):
    an autopilot that turns at that limit flies the primitive exactly."""

    def __init__(self, primitives: PrimitiveSet, lead_s: float = 5.0):
        self.primitives = primitives
        self.lead_s = lead_s
        self.action: int | None = None
        self._start: AircraftState | None = None

    def start(self, action: int, state: AircraftState) -> None:
        if not 0 <= action < self.primitives.size:
            raise ValueError(f"primitive index {action} out of range 0..{self.primitives.size - 1}")
        self.action = int(action)
        self._start = state

    @property
    def active(self) -> bool:
        return self.action is not None

    def elapsed(self, t: float) -> float:
        """Seconds the primitive in flight has been flown (inf: none)."""
        return math.inf if self._start is None else t - self._start.t

    def targets(self, t: float) -> GuidedTargets:
        if self.action is None or self._start is None:
            raise RuntimeError("no primitive started")
        p, a, s = self.primitives, self.action, self._start
        elapsed = min(max(t - s.t + self.lead_s, 0.0), p.duration)
        omega = float(p.turn_rate[a])
        climb = float(p.climb_rate[a])
        return GuidedTargets(
            airspeed=float(p.airspeed[a]),
            climb_rate=abs(climb),
            altitude=s.alt + climb * p.duration,
            heading=(s.heading + omega * elapsed) % (2 * math.pi),
            lateral_accel=abs(float(p.horizontal_speed[a]) * omega),
        )


def track_errors(tracks: np.ndarray, target: np.ndarray, vertical_weight: float) -> np.ndarray:
    """Mean distance (m) of each primitive's track (A, T+1, 3) from a target
    track (T, 3) sampled at the same times, vertical error weighted."""
    d = tracks[:, 1:, :] - target[None]
    dist = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + (vertical_weight * d[..., 2]) ** 2)
    return dist.mean(axis=1)


def error_distribution(errors: np.ndarray, temperature: float) -> np.ndarray:
    """p ∝ exp(-error / temperature) over primitives."""
    score = -(errors - errors.min()) / temperature
    p = np.exp(score)
    return p / p.sum()
