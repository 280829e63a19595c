"""A world: a clock, a steady wind, and aircraft each driven by a controller.

Every aircraft is driven the same way (DESIGN.md, Worlds and controllers): its
controller emits guided targets and its autopilot (here the FDM's own
tracking) follows them. The world knows nothing of experiments; self-play,
data generation and the demo watch it from outside.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from companion.autonomy.scene import build_scene
from companion.track import HISTORY_PERIOD_S, TrackHistory
from companion.types import Agent, AircraftState, GuidedTargets, Scene


class Controller(Protocol):
    """Who flies an aircraft: a pattern pilot, a planner's pilot, a MAVLink
    endpoint's companion (sitl.traffic)."""
    finished: bool                # its flight is over (stopped, taxied clear): the world lets it go

    def update(self, t: float, own: AircraftState, view: "WorldView") -> GuidedTargets | None:
        """Targets for the aircraft now (None keeps the previous ones)."""


class Vehicle(Protocol):
    """An aircraft's flight model with its autopilot (sitl.vehicle: kinematic,
    JSBSim with the guided autopilot, or ArduPlane's firmware on JSBSim)."""

    @property
    def state(self) -> AircraftState: ...

    def set_targets(self, targets: GuidedTargets | None) -> None: ...
    def step(self, dt: float, wind_en=(0.0, 0.0)): ...


@dataclass
class WorldAircraft:
    id: str
    fdm: Vehicle
    controller: Controller
    goal: str                     # runway ident it lands on
    active: bool = True
    airborne: bool = True
    history: TrackHistory = field(default_factory=TrackHistory)
    icao: int | None = None       # ADS-B address; None = derived from the id

    @property
    def state(self) -> AircraftState:
        return self.fdm.state


class WorldView:
    """What a controller may observe: the other active aircraft and the wind."""

    def __init__(self, world: "World", own_id: str):
        self.world = world
        self.own_id = own_id

    @property
    def wind_en(self):
        return self.world.wind_en

    def scene(self) -> Scene:
        others = [self.world.agent(a.id) for a in self.world.aircraft.values()
                  if a.active and a.id != self.own_id]
        return build_scene(self.world.time, self.world.agent(self.own_id), others, self.world.wind_en)


class World:
    """`dt` is the step the FDMs are advanced by and the controllers asked
    at; the track history the social model reads is kept at 1 Hz whatever
    the step (companion.autonomy.scene)."""

    def __init__(self, wind_en=(0.0, 0.0), dt: float = 1.0):
        self.wind_en = (float(wind_en[0]), float(wind_en[1]))
        self.dt = float(dt)
        self.time = 0.0
        self.steps = 0                # time = steps * dt, rounded: no drift over long runs
        self.aircraft: dict[str, WorldAircraft] = {}
        self._next_history = HISTORY_PERIOD_S

    def add(self, ident: str, fdm: Vehicle, controller: Controller, goal: str) -> WorldAircraft:
        if ident in self.aircraft:
            raise ValueError(f"aircraft {ident!r} already in the world")
        ac = WorldAircraft(ident, fdm, controller, goal)
        ac.history.add(self.time, fdm.state.position)
        self.aircraft[ident] = ac
        return ac

    def agent(self, ident: str) -> Agent:
        ac = self.aircraft[ident]
        return Agent(ac.id, ac.state, ac.goal, ac.history.samples(), ac.airborne)

    def active(self) -> list[WorldAircraft]:
        return [a for a in self.aircraft.values() if a.active]

    def step(self) -> None:
        """Controllers decide on the state at `time`, then everyone flies dt."""
        for ac in self.active():
            targets = ac.controller.update(self.time, ac.state, WorldView(self, ac.id))
            if targets is not None:
                ac.fdm.set_targets(targets)
        for ac in self.active():
            ac.fdm.step(self.dt, self.wind_en)
        self.steps += 1
        self.time = round(self.steps * self.dt, 9)
        if self.time >= self._next_history - 1e-9:
            for ac in self.active():
                ac.history.add(self.time, ac.state.position)
            self._next_history += HISTORY_PERIOD_S
        for ac in self.active():       # a controller may declare its flight over
            if ac.controller.finished:
                ac.active = False
