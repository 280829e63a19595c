"""Baseline: the reference path followed by a simple guidance law, with
DO-365 detect-and-avoid bands (DAIDALUS's way) on top.

Every second (not every 20 s: DAA runs at 1 Hz), for each of the
aircraft's flyable primitives:
  * the ownship flies the primitive for its 20 s, then straight on at the
    velocity it ends with, out to the alerting time (DO-365's corrective
    alert: 55 s en route, 45 s in the terminal area);
  * every airborne intruder flies on at its present velocity (DAIDALUS
    assumes traffic does not manoeuvre);
  * the primitive is in a conflict band if some sample second violates well
    clear (companion.rules.well_clear: the terminal-area volume inside the DAA
    terminal area, the en-route one with tau_mod outside).
The guidance law is the reference term alone (p_r, paper Eq. 2), on the
planner's 20-s schedule: of the primitives with no conflict, the one that
follows the reference best, flown for its 20 s unless it enters a conflict
band first (then the bands choose again at once).
With none (DAIDALUS's RECOVERY bands) it flies the primitive that spends
the fewest seconds of the horizon in violation (back to well clear
soonest), then the one whose violation comes latest, then the one that
passes farthest. No search, no
social model, no guard: what a DAA-equipped path follower does.
"""
from __future__ import annotations

import numpy as np

from ..types import Scene
from ..rules.well_clear import EN_ROUTE, TERMINAL, in_terminal_area, violation
from .base import Decision, RootSummary, timer
from .context import PlanningContext, check_scene


class DaaPlanner:
    name = "daa"
    guarded = False          # its bands are its own safety layer, not SoRTS's guard

    def __init__(self, ctx: PlanningContext):
        self.ctx = ctx
        self.params = ctx.params.daa
        self.decision_interval_s = self.params.period_s
        self._flying: tuple[int, float] | None = None    # (primitive, when chosen) of the guidance law

    def decide(self, scene: Scene, budget_s: float | None = None) -> Decision:
        t0 = timer()
        check_scene(scene, self.ctx)
        ctx, prims = self.ctx, self.ctx.primitives
        ego, elev = scene.ego, ctx.airport.field_elevation
        kept = self._flying
        if kept is not None and scene.time - kept[1] < prims.duration - 1e-9:
            # the guidance law's primitive, flown on: still above the floor and clear? (one primitive)
            pos, _ = prims.rollout_state(ego.state, scene.wind_en)
            one = slice(kept[0], kept[0] + 1)
            mine = pos[one]
            gate = ctx.runway(ego).gate_crossing(mine, ctx.rules.gate, elev)
            if np.isinf(self._bands(scene, mine)[0][0]) and \
                    ctx.above_floor(mine, gate, ctx.runway(ego), prims.airspeed[one])[0]:
                return Decision(kept[0], timer() - t0, 0, None, info={"band": "none", "kept": True})
        pos, _, p_r = ctx.reference_prior(ego, scene.wind_en)
        first, inside, closest, horizon = self._bands(scene, pos)
        # the floor as SoRTS keeps it: nothing below it before the landing gate
        gate = ctx.runway(ego).gate_crossing(pos, ctx.rules.gate, elev)
        flyable = prims.flyable & ctx.above_floor(pos, gate, ctx.runway(ego), prims.airspeed)
        if not flyable.any():
            flyable = prims.flyable
        clear = flyable & np.isinf(first)
        if clear.any():
            a, band = int(np.argmax(np.where(clear, p_r, -1.0))), "none"
        else:            # recovery: back to well clear soonest, then the latest violation, the widest pass,
            order = np.lexsort((-p_r, -closest, -first, inside))   # then the reference
            a, band = int(next(i for i in order if flyable[i])), "recovery"
        self._flying = (a, scene.time)
        root = RootSummary.of(np.zeros(len(p_r)), np.where(np.isinf(first), horizon, first),
                              np.zeros(len(p_r)), p_r, clear)
        return Decision(a, timer() - t0, 0, None, info={"band": band, "conflicts": int((~clear & flyable).sum())},
                        root=root)

    def _bands(self, scene: Scene, pos: np.ndarray):
        """For each primitive track (A, T+1, 3): the first second of the
        horizon it violates well clear with someone (inf: never), the seconds
        in violation, the closest horizontal pass from 1 s on, and the horizon."""
        p, elev = self.params, self.ctx.airport.field_elevation
        ego = scene.ego.state
        terminal = bool(in_terminal_area(ego.east, ego.north, ego.alt - elev))
        horizon = p.alert_terminal_s if terminal else p.alert_en_route_s
        own = _straight_on(pos, self.ctx.primitives.duration / (pos.shape[1] - 1), horizon)   # (A, S, 3)
        own_vel = np.gradient(own, axis=1)                                                  # m/s, 1-s samples
        in_dta = in_terminal_area(own[..., 0], own[..., 1], own[..., 2] - elev)
        first = np.full(len(pos), np.inf)
        inside = np.zeros(len(pos))
        closest = np.full(len(pos), np.inf)
        times = np.arange(own.shape[1], dtype=float)
        for other in scene.others:
            s = other.state
            if not other.airborne or s.alt - elev < p.ignore_below_m:
                continue
            vel = s.ground_velocity(scene.wind_en)
            path = s.position[None, :] + times[:, None] * vel[None, :]                # (S, 3)
            rel, rel_v = path[None] - own, vel[None, None] - own_vel
            hit = np.where(in_dta, violation(rel, rel_v, TERMINAL), violation(rel, rel_v, EN_ROUTE))
            first = np.minimum(first, np.where(hit.any(axis=1), np.argmax(hit, axis=1), np.inf))
            inside = inside + hit.sum(axis=1)
            closest = np.minimum(closest, np.hypot(rel[:, 1:, 0], rel[:, 1:, 1]).min(axis=1))
        return first, inside, closest, horizon


def _straight_on(pos: np.ndarray, dt: float, horizon_s: float) -> np.ndarray:
    """The primitives' tracks (A, T+1, 3), sampled every `dt` s, at whole
    seconds and extended straight on at their final velocity out to
    `horizon_s` (A, S, 3)."""
    end = dt * (pos.shape[1] - 1)
    steps = np.arange(int(np.floor(horizon_s)) + 1, dtype=float)
    at = np.minimum(steps, end) / dt                       # fractional sample index
    i0 = np.minimum(np.floor(at).astype(int), pos.shape[1] - 2)
    f = (at - i0)[None, :, None]
    inside = pos[:, i0] * (1 - f) + pos[:, i0 + 1] * f
    v_end = (pos[:, -1] - pos[:, -2]) / dt
    return inside + np.maximum(steps - end, 0.0)[None, :, None] * v_end[:, None, :]
