"""Controllers that live inside the simulator process."""
from __future__ import annotations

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
