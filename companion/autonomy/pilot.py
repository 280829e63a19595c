"""What a planner-flown aircraft does between two primitives, in one place:
the companion app and the SITL's in-process SoRTS traffic both fly this.

Every `period_s` it streams guided targets for the primitive being flown;
when that primitive's 20 s are up (on the vehicle's clock) it asks the
planner for the next one. With an approach profile it also ends the flight
as a pilot would: on an established short final it hands over to the AUTO
landing; over the runway low without a handover it climbs out on the
runway heading (the missed approach) and then plans a new pattern.

Between decisions its guard (companion.autonomy.guard) watches every
second: a conflict the plan did not foresee re-plans at once, and if the
new plan still loses separation soon, it escapes (counted in `replans`,
`escapes` and the events). With real landings, before each scheduled
decision its sequencer (companion.autonomy.sequencing) may give it a 360 on
the arrival leg to keep the runway sequence.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import Callable

from ..aircraft import ApproachProfile
from ..airspace.airport import Airport, Runway
from ..sorts import Decision, Planner, PrimitiveExecutor, PrimitiveSet
from ..types import Agent, AircraftState, GuidedTargets, Scene
from .approach import (GoAroundRules, climb_out_done, climb_out_targets, landing_conflict,
                       missed_approach, on_speed, short_final, slowed_for_final, unstabilised)
from .guard import SeparationGuard
from .sequencing import ORBIT_DONE, Sequencer

log = logging.getLogger(__name__)
NEW_PATTERN = "new pattern from here"     # the event replays start a new reference path at
NEW_CIRCUIT = "new circuit from the climb-out"   # ... or, after a climb-out, the circuit from the next decision
GATE_REARM_M = 15.0                       # above the gate by this, its go-around is over
# how the events of a go-around of each kind begin: off the AUTO landing, the missed approach, the gate's
GO_AROUND_EVENTS = ("go around", "missed approach", "unstabilised")
# events the crew is told of as they happen (a go-around off the AUTO landing is told as it leaves it)
ANNOUNCED_EVENTS = ("missed approach", "unstabilised", "fallback", "escape")


@dataclass(frozen=True)
class PilotStep:
    """What the pilot wants now."""
    targets: GuidedTargets | None = None   # targets to fly (None: keep the current ones)
    hand_over: bool = False                # hand over to the AUTO landing now
    go_around: str | None = None           # leave the AUTO landing (why): back to GUIDED, climbing out
    decision: Decision | None = None       # the decision made at this step, if any


@dataclass(frozen=True)
class Landing:
    """Where and how this aircraft lands (None in a world that ends a flight
    at the landing gate, such as the kinematic one)."""
    airport: Airport
    runway: Runway
    approach: ApproachProfile
    go_around: GoAroundRules = GoAroundRules()


class PlannerPilot:
    def __init__(self, ident: str, planner: Planner, primitives: PrimitiveSet, lead_s: float,
                 period_s: float = 1.0, landing: Landing | None = None,
                 deadline_s: float | None = None, planner_errors_fatal: bool = True):
        self.id = ident
        self.planner = planner
        self.executor = PrimitiveExecutor(primitives, lead_s)
        self.interval = planner.decision_interval_s or primitives.duration
        self.period_s = period_s
        self.landing = landing
        self.deadline_s = deadline_s
        self.planner_errors_fatal = planner_errors_fatal
        self.next_decision: float | None = None
        self.next_t = 0.0
        self.handed_over = False
        self.climbing_out = False
        self._circuit_due = False         # the climb-out is done: the next decision flies the circuit from there
        self.decisions: list[Decision] = []
        self.events: list[tuple[float, str]] = []
        ctx = planner.ctx
        g = ctx.params.guard
        self.guard = (SeparationGuard(g, ctx.params.separation, primitives, ctx.airport.field_elevation)
                      if g.enabled and planner.guarded else None)
        # with real landings the runway is held after each one: the sequence is kept beyond the tree
        sq = ctx.params.sequencing
        self.sequencer = (Sequencer(sq, ctx, ident, landing.runway.pattern_side)
                          if landing is not None and sq.enabled and planner.guarded else None)
        self.floor_alt = ctx.airport.field_elevation + ctx.params.min_height
        self.replans = 0
        self.escapes = 0
        self._replanned_at = -float("inf")
        self._unresolved: tuple[str, float] | None = None   # (neighbour, when) a re-plan did not resolve
        self._gate_armed = True           # the stabilised-approach gate; off after its go-around until above it
        self.go_arounds = 0               # every kind: at the gate, a missed approach, off the AUTO landing
        self._escaped_at = -float("inf")      # an escape from a climb-out began (flown for `interval`)
        self._climb_out_heading: float | None = None   # after such an escape: the climb-out's heading

    # -- the step -----------------------------------------------------------------------
    def step(self, t: float, own: AircraftState, scene: Callable[[], Scene],
             everyone: Callable[[], list[Agent]] | None = None, wind_en=(0.0, 0.0)) -> PilotStep:
        """`scene` builds the planner's scene (only when a decision is due);
        `everyone` (default: the scene's others) is every aircraft known, which
        the watch over the final looks at."""
        if self.handed_over:
            return self._watch_final(t, own, scene, everyone, wind_en)
        if self.landing is not None:
            L = self.landing
            elev = L.airport.field_elevation
            if self.climbing_out:         # a go-around is flown to its end, but not into traffic
                return self._watch_climb_out(t, own, scene, self._climb_out(t, own))
            why = unstabilised(L.runway, own, elev, L.approach) if self._gate_armed else None
            if why is not None:
                # climbed out first, then a new pattern from the go-around height. Left to the
                # planner from the gate, one flew on at 100 ft AGL for 150 s (its new pattern's
                # climbing moves pruned or costed away) and in light gusts into the ground; in
                # calm air others sank to 77 ft (seed 91)
                self._gate_armed = False
                self._begin_climb_out(t, f"unstabilised: {why}: go around")
                return self._watch_climb_out(t, own, scene, self._climb_out(t, own))
            if own.alt - elev >= L.approach.stabilised_height + GATE_REARM_M:
                self._gate_armed = True
            # (an escape from a climb-out is part of the climb-out, above: no handover while it is
            # flown; handed over again at once, low in the funnel, the occupied runway sent one
            # round again five times in 13 s on seed 91)
            # handed over on speed only: the AUTO landing (idle on its glide path) slows ~1 kt/s,
            # and in the funnel the targets are already slowed for the final
            if short_final(L.runway, own, elev, L.approach) and on_speed(own, L.approach):
                self.handed_over = True
                self._event(t, "short final: AUTO landing")
                return PilotStep(hand_over=True)
            if missed_approach(L.runway, own, elev, L.approach):
                return self._climb_out(t, own)
        if t + 1e-9 < self.next_t:
            return PilotStep()
        self.next_t = t + self.period_s
        decision = None
        if self.decision_due(t):
            sc = scene()
            if self._circuit_due:        # first: the sequence is judged along the circuit
                self._circuit_due = False
                self.planner.ctx.rejoin_circuit(sc.ego)
            # the sequence is kept with every aircraft known, not only the planner's nearest few
            spacing = (self.sequencer.check(sc, everyone() if everyone is not None else None)
                       if self.sequencer is not None else None)
            if spacing is not None:
                self._event(t, spacing)
            decision = self._decide(sc)
            self._fly_decision(t, own, sc, decision)
        elif self.guard is not None and t - self._replanned_at >= self.guard.rules.replan_interval_s - 1e-9:
            sc = scene()
            alarm = self.guard.check(t, own, sc.others, sc.wind_en)
            if alarm is not None:
                decision = self._replan(t, own, sc, alarm.why)
        targets = self.executor.targets(t)
        if self.landing is not None:
            targets = slowed_for_final(targets, self.landing.runway, own, self.landing.approach)
        return PilotStep(targets, decision=decision)

    def _fly_decision(self, t: float, own: AircraftState, sc: Scene, decision: Decision) -> None:
        self.decisions.append(decision)
        ex = self.executor
        # a planner that decides more often than a primitive lasts (the DAA baseline, every second)
        # and chooses the primitive in flight again keeps flying it: restarted every second, a
        # turn's heading target would stay one lead ahead and the turn would be flown wide
        carry_on = (self.interval < ex.primitives.duration and ex.action == decision.action
                    and ex.elapsed(t) < ex.primitives.duration - 1e-9)
        if not carry_on:
            ex.start(decision.action, own)
        self.next_decision = t + self.interval
        if self.guard is not None:
            self.guard.planned(t, own, decision.action, sc.others, sc.wind_en)

    def _replan(self, t: float, own: AircraftState, sc: Scene, why: str) -> Decision:
        """An event-triggered decision now (the 20-s schedule restarts from
        it); if even that plan loses separation within `escape_within_s`,
        the escape manoeuvre instead."""
        self._replanned_at = t
        self.replans += 1
        self._event(t, f"re-plan: {why}")
        d = self._decide(sc)
        d.info["trigger"] = why
        g = self.guard
        still = g.first_conflict(own, d.action, sc.others, sc.wind_en)
        before, self._unresolved = self._unresolved, (still.who, t) if still is not None else None
        # escalation (when on): the re-plan before this one, for the same neighbour, did not resolve it either
        again = (g.rules.escalate_within_s > 0 and still is not None and still.in_s <= g.rules.escalate_within_s
                 and before is not None and before[0] == still.who
                 and t - before[1] <= 2 * g.rules.replan_interval_s + 1e-9)
        if still is not None and (still.in_s <= g.rules.escape_within_s or again):
            action = self._escape(t, own, sc, f"separation from {still.who} lost in {still.in_s:.0f} s on the "
                                              f"{'second plan in a row' if again else 'plan'}")
            d = Decision(action, d.elapsed_s, d.simulations, None,
                         {"trigger": why, "escape": True, "planned_action": int(d.action)}, d.root)
        self._fly_decision(t, own, sc, d)
        return d

    def _watch_final(self, t, own, scene, everyone, wind_en) -> PilotStep:
        """Handed over, still in the air: another aircraft closing on the final,
        or the runway occupied as we arrive, is a go-around (the autopilot's
        own ADS-B avoidance does nothing in the landing stage); so is an AUTO
        approach that is not stabilised by the gate (handed over fast above
        it, one flew the AUTO final at 95 kt, floated and ran off the end)."""
        L = self.landing
        if L is None or own.alt - L.airport.field_elevation < L.go_around.lowest or t + 1e-9 < self.next_t:
            return PilotStep()
        self.next_t = t + self.period_s
        elev = L.airport.field_elevation
        why = unstabilised(L.runway, own, elev, L.approach, handed_over=True) if self._gate_armed else None
        if why is not None:
            self._gate_armed = False
            why = f"unstabilised: {why}"
        else:
            others = everyone() if everyone is not None else list(scene().others)
            why = landing_conflict(L.runway, own, others, elev, L.go_around, wind_en)
        if why is None:
            return PilotStep()
        self.go_around(t, why)
        return PilotStep(climb_out_targets(L.runway, L.airport.field_elevation, L.approach), go_around=why)

    def decision_due(self, t: float) -> bool:
        return self.next_decision is None or t >= self.next_decision - 1e-9

    def seconds_to_decision(self, t: float) -> float:
        return 0.0 if self.next_decision is None else max(self.next_decision - t, 0.0)

    def new_pattern(self, t: float, circuit: bool = False) -> None:
        """Forget the reference path (a new pattern is planned from where the
        aircraft is; `circuit`: after a climb-out, the circuit from there)
        and decide at the next step."""
        self.planner.ctx.forget(self.id)
        if self.sequencer is not None:
            self.sequencer.new_arrival()
        self.next_decision = None
        self.handed_over = self.climbing_out = False
        self._climb_out_heading = None
        self._circuit_due = circuit
        self._event(t, NEW_CIRCUIT if circuit else NEW_PATTERN)

    def go_around(self, t: float, why: str) -> None:
        """Abandon the landing handed over (a conflict on final): climb out on
        the runway heading, then a new pattern."""
        self.handed_over = False
        self._begin_climb_out(t, f"go around: {why}")

    def _begin_climb_out(self, t: float, what: str) -> None:
        """Every go-around (the gate's, a missed approach, off the AUTO
        landing) climbs out on the runway heading to the go-around height."""
        self.climbing_out = True
        self._climb_out_heading = None            # on the runway heading
        self.go_arounds += 1
        self._event(t, what)

    def watching_landing(self) -> None:
        """Handed over before this pilot existed (a restarted companion finds
        the AUTO landing under way): watch the final."""
        self.handed_over = True

    def cancel_handover(self) -> None:
        """The handover could not happen yet (no landing mission on board): fly on."""
        self.handed_over = False

    def resume(self, t: float) -> None:
        """After a pause (the pilot took over, the link dropped, the vehicle
        rebooted and its clock began again): the primitive in flight is stale,
        decide afresh now; a handover that was under way is over (the vehicle
        is back in GUIDED); so is a 360 for spacing (the sequence is judged
        again at the decision). Nothing waits on a time of the old clock."""
        self.next_decision = None
        self.next_t = 0.0
        self.handed_over = False
        self._escaped_at = -float("inf")       # an escape in flight is abandoned with the rest
        self._replanned_at = -float("inf")
        self._unresolved = None
        if self.sequencer is not None and self.sequencer.orbit is not None:
            self.sequencer.end_orbit()
            self._event(t, ORBIT_DONE)         # a replay ends it here too

    # -- pieces ----------------------------------------------------------------------------
    def _decide(self, scene: Scene) -> Decision:
        """The planner's decision, or, when it fails or overruns the deadline
        (only where errors are not fatal: the app), the primitive that best
        follows the reference, marked as a fallback."""
        budget = self.deadline_s / 2.0 if self.deadline_s else None
        try:
            d = self.planner.decide(scene, budget)
        except Exception as exc:      # the app must keep flying whatever the planner does
            if self.planner_errors_fatal:
                raise
            log.error("planner failed: %s: %s", type(exc).__name__, exc)
            return self._fallback(scene, f"planner error: {type(exc).__name__}: {exc}")
        if self.deadline_s and d.elapsed_s > self.deadline_s and not self.planner_errors_fatal:
            return self._fallback(scene, f"planner overran its deadline ({d.elapsed_s:.2f} s > "
                                         f"{self.deadline_s:.2f} s)", d.elapsed_s)
        return d

    def _fallback(self, scene: Scene, why: str, elapsed: float = 0.0) -> Decision:
        self._event(scene.time, f"fallback: {why}")
        action = self.planner.ctx.reference_action(scene)
        return Decision(action, elapsed, 0, None, {"fallback": why})

    def _climb_out(self, t: float, own: AircraftState) -> PilotStep:
        L = self.landing
        elev = L.airport.field_elevation
        if self._escaping(t):                        # an escape from the climb-out: flown to its end
            return PilotStep(self.executor.targets(t))
        if not self.climbing_out:
            self._begin_climb_out(t, "missed approach: climbing out on the runway heading")
        elif climb_out_done(own, elev, L.approach):
            self.climbing_out = False
            self._event(t, "climb-out done")
            # the circuit, as pilots rejoin: a new pattern from a climb-out that ended aligned short of
            # the threshold (a go-around at the gate 1.7 km out) was a straight-in from 750 ft AGL, and
            # another go-around. After an escape it is wherever the escape took it: a new pattern
            self.new_pattern(t, circuit=self._climb_out_heading is None)
            self.next_t = t
            return PilotStep()
        targets = climb_out_targets(L.runway, elev, L.approach)
        if self._climb_out_heading is not None:
            targets = replace(targets, heading=self._climb_out_heading)
        return PilotStep(targets)

    def _watch_climb_out(self, t: float, own: AircraftState, scene: Callable[[], Scene],
                         step: PilotStep) -> PilotStep:
        """The guard during a climb-out (two aircraft going around at once fly
        the same runway heading): once a second the climb-out is probed as its
        nearest primitive, or, while an escape from it is flown, the escape; a
        loss predicted within `act_within_s` is an escape (a new one at most
        every `replan_interval_s`). The escape climbs as the climb-out did, and
        after it the climb-out goes on, the way the escape ended, to the
        go-around height: the go-around ends only there."""
        g = self.guard
        if g is None or not self.climbing_out or t + 1e-9 < self.next_t:
            return step
        self.next_t = t + self.period_s
        escaping = self._escaping(t)
        if escaping and t - self._escaped_at < g.rules.replan_interval_s - 1e-9:
            return step
        L, sc = self.landing, scene()
        probe = (self.executor.action if escaping else
                 self.executor.primitives.nearest(L.approach.go_around_speed, 0.0, L.approach.go_around_climb))
        c = g.first_conflict(own, probe, sc.others, sc.wind_en)
        if c is None or c.in_s > g.rules.act_within_s:
            return step
        # climbing, as the climb-out did: one flown level at 120 ft AGL, then a 30-degree turn
        # there, flew into the ground (seed 91)
        action = self._escape(t, own, sc, f"climbing out: separation from {c.who} lost in {c.in_s:.0f} s",
                              min_climb=self._climb_out_climb())
        self._gate_armed = False
        self.executor.start(action, own)
        self._escaped_at = t
        self.next_decision = t + self.interval
        g.planned(t, own, action, sc.others, sc.wind_en)
        # a new pattern planned from where the escape left it, 203 ft AGL 1 km from the field,
        # descended into the ground (seed 21, 3 agents, MAVLink world, episode 12)
        self._climb_out_heading = self.executor.targets(t + self.interval).heading
        return PilotStep(self.executor.targets(t))

    def _escaping(self, t: float) -> bool:
        """An escape from the climb-out is being flown (its one primitive)."""
        return t + 1e-9 < self._escaped_at + self.interval

    def _climb_out_climb(self) -> float:
        """The climb rate of the climb-out's nearest primitive (what an escape
        from it keeps at least)."""
        L = self.landing
        prims = self.executor.primitives
        return float(prims.climb_rate[prims.nearest(L.approach.go_around_speed, 0.0, L.approach.go_around_climb)])

    def _escape(self, t: float, own: AircraftState, sc: Scene, why: str, min_climb: float | None = None) -> int:
        """The guard's last resort, counted and told as an event: the primitive
        chosen for separation alone."""
        action, clear = self.guard.escape(own, sc.others, sc.wind_en, self.floor_alt, min_climb)
        self.escapes += 1
        p = self.executor.primitives.describe(action)
        self._event(t, f"escape: {p['airspeed_kt']:.0f} kt, bank {p['bank_deg']:+.0f}, "
                       f"{p['climb_rate_fpm']:+.0f} ft/min ({why}; {clear:.0f} m at worst on the escape)")
        return action

    def _event(self, t: float, what: str) -> None:
        self.events.append((t, what))
        log.debug("%s t=%.0f s: %s", self.id, t, what)
