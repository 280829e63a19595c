"""The one recipe for a planner-flown aircraft, used by the app (`companion
run`), `sitl run`'s in-process SoRTS traffic and self-play: the pattern the
aircraft's type flies, its reference path from where it starts, and the
pilot that asks the planner every 20 s and flies its primitives."""
from __future__ import annotations

from ..airspace.airport import PatternRules, Runway
from ..airspace.refpath import ReferencePath
from ..sorts import Planner, PlanningContext
from ..types import AircraftState
from .pilot import Landing, PlannerPilot


def planner_flight(ctx: PlanningContext, ident: str, planner: Planner, runway: Runway, start: AircraftState, *,
                   rules: PatternRules | None = None, path: ReferencePath | None = None, period_s: float = 1.0,
                   landing: Landing | None = None, deadline_s: float | None = None,
                   planner_errors_fatal: bool = True) -> PlannerPilot:
    """A pilot flying `planner` for aircraft `ident`, from `start` to `runway`.

    rules: the pattern this aircraft flies (e.g. the type's downwind
    extension), kept for it after a go-around too (default: the context's);
    path: its reference path if already made (default: the pattern from
    `start` with those rules); period_s: how often the pilot acts (1 s, or
    a kinematic world's step); landing: the AUTO landing it hands over to
    (none: a kinematic world lands at the gate); deadline_s: a decision's
    wall-time limit, and whether a planner error stops the flight or the
    pilot falls back to the reference (the app's choice)."""
    if rules is not None:
        ctx.set_rules(ident, rules)
    if path is None:
        path = ctx.airport.pattern_path(runway, start, ctx.rules_of(ident))
    ctx.set_reference_path(ident, path)
    return PlannerPilot(ident, planner, ctx.params.primitives, ctx.params.executor_lead, period_s, landing,
                        deadline_s=deadline_s, planner_errors_fatal=planner_errors_fatal)
