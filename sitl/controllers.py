"""Controllers that live inside the simulator process."""
from __future__ import annotations

import math

from companion.airport import Runway
from companion.sorts.planner import Decision, Planner
from companion.sorts.primitives import PrimitiveExecutor, PrimitiveSet
from companion.types import AircraftState, GuidedTargets


class PlannerController:
    """An in-process planner: decides every primitive duration on the world
    clock and flies the chosen primitive as guided targets."""

    def __init__(self, planner: Planner, primitives: PrimitiveSet, lead_s: float):
        self.planner = planner
        self.executor = PrimitiveExecutor(primitives, lead_s)
        self.interval = primitives.duration
        self.next_decision: float | None = None
        self.decisions: list[Decision] = []

    def update(self, t: float, own: AircraftState, view) -> GuidedTargets:
        if self.next_decision is None or t >= self.next_decision - 1e-9:
            decision = self.planner.decide(view.scene())
            self.decisions.append(decision)
            self.executor.start(decision.action, own)
            self.next_decision = t + self.interval
        return self.executor.targets(t)

    def missed_approach(self, agent_id: str) -> None:
        """After a go-around's climb-out: a new pattern from here, decided now."""
        self.planner.ctx.forget(agent_id)
        self.next_decision = None


class RolloutController:
    """After touchdown: roll along the runway, slowing to taxi speed, on the
    ground, for the runway occupancy time; then the flight is over."""

    def __init__(self, runway: Runway, field_elevation: float, landed_at: float,
                 occupancy_s: float, taxi_speed: float = 8.0):
        self.runway = runway
        self.field_elevation = field_elevation
        self.landed_at = landed_at
        self.occupancy_s = occupancy_s
        self.taxi_speed = taxi_speed
        self.finished = False

    def update(self, t: float, own: AircraftState, view) -> GuidedTargets:
        elapsed = t - self.landed_at
        self.finished = elapsed >= self.occupancy_s
        frac = min(max(elapsed / max(self.occupancy_s, 1e-6), 0.0), 1.0)
        speed = max(own.airspeed * (1.0 - 0.15 * frac) if elapsed > 0 else own.airspeed,
                    self.taxi_speed)
        return GuidedTargets(speed, 5.0, self.field_elevation, self.runway.heading % (2 * math.pi),
                             3.0)
