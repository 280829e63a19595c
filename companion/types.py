"""Shared domain types: aircraft state, agents in a scene, guided targets.

Defined once here and used by the planner, the link layer and the SITL.
All fields are SI: metres, seconds, radians, m/s. Positions are in the
airport's local frame (east, north, altitude MSL); headings are compass
bearings (0 = north, clockwise) and a positive turn rate turns right.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def require_finite(what: str, **values: float) -> None:
    """Raise ValueError naming the first non-finite field: a NaN must never
    reach the planner and come out as a silent, meaningless plan."""
    for name, value in values.items():
        if not math.isfinite(value):
            raise ValueError(f"{what}: field '{name}' is not a finite number ({value!r})")


@dataclass(frozen=True)
class AircraftState:
    t: float                 # s, vehicle clock
    east: float              # m
    north: float             # m
    alt: float               # m MSL
    heading: float           # rad, air heading (compass)
    airspeed: float          # m/s, true airspeed (3-D)
    climb_rate: float = 0.0  # m/s, positive up
    turn_rate: float = 0.0   # rad/s, positive right

    def __post_init__(self):
        require_finite("AircraftState", t=self.t, east=self.east, north=self.north,
                       alt=self.alt, heading=self.heading, airspeed=self.airspeed,
                       climb_rate=self.climb_rate, turn_rate=self.turn_rate)

    @property
    def position(self) -> np.ndarray:
        return np.array([self.east, self.north, self.alt])

    @property
    def horizontal_speed(self) -> float:
        return math.sqrt(max(self.airspeed ** 2 - self.climb_rate ** 2, 0.0))

    def ground_velocity(self, wind_en=(0.0, 0.0)) -> np.ndarray:
        """(east, north, up) m/s over the ground in a steady wind."""
        vh = self.horizontal_speed
        return np.array([vh * math.sin(self.heading) + wind_en[0],
                         vh * math.cos(self.heading) + wind_en[1],
                         self.climb_rate])


@dataclass(frozen=True)
class Agent:
    """An aircraft as the planner sees it: its state, the recent track and
    its goal (the runway it is landing on)."""

    id: str
    state: AircraftState
    goal: str                                  # runway ident it lands on
    history: np.ndarray = field(default=None)  # (k, 3) past positions at 1 Hz, oldest first
    airborne: bool = True                      # False: on the runway (landed, rolling out)

    def __post_init__(self):
        if self.history is None:
            object.__setattr__(self, "history", self.state.position[None, :])
        hist = np.asarray(self.history, dtype=float)
        if hist.ndim != 2 or hist.shape[1] != 3:
            raise ValueError(f"Agent {self.id}: history must be (k, 3), got {hist.shape}")
        if not np.all(np.isfinite(hist)):
            raise ValueError(f"Agent {self.id}: history holds non-finite positions")
        object.__setattr__(self, "history", hist)


@dataclass(frozen=True)
class Scene:
    """Everything one decision is made from."""

    time: float
    ego: Agent
    others: tuple[Agent, ...]
    wind_en: tuple[float, float] = (0.0, 0.0)   # m/s the air moves toward (east, north)

    def __post_init__(self):
        require_finite("Scene", time=self.time, wind_east=self.wind_en[0],
                       wind_north=self.wind_en[1])

    @property
    def agents(self) -> tuple[Agent, ...]:
        return (self.ego,) + tuple(self.others)


@dataclass(frozen=True)
class GuidedTargets:
    """What a controller asks the autopilot to hold (ArduPlane GUIDED:
    43000 airspeed, 43001 altitude with climb rate, 43002 heading with a
    lateral-acceleration limit)."""

    airspeed: float            # m/s, true (an autopilot wants it as EAS/CAS: converted at its door)
    climb_rate: float          # m/s magnitude used to reach `altitude`
    altitude: float            # m MSL
    heading: float             # rad compass
    lateral_accel: float       # m/s^2, turn limit (g * tan(bank))

    def __post_init__(self):
        require_finite("GuidedTargets", airspeed=self.airspeed, climb_rate=self.climb_rate,
                       altitude=self.altitude, heading=self.heading,
                       lateral_accel=self.lateral_accel)


@dataclass(frozen=True)
class MissionItem:
    """One item of an autopilot mission, as MAVLink's mission protocol carries
    it: `command` is the MAV_CMD number; item 0 is home (ArduPilot)."""

    seq: int
    command: int
    lat: float              # deg
    lon: float              # deg
    alt: float              # m MSL
    params: tuple = ()
