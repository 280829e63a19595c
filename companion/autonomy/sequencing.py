"""Spacing in the pattern behind the aircraft landing before us, the way a
pilot does it: before the base turn, if we would cross the threshold less
than the landing gap behind the one ahead, extend the downwind by the
deficit (the reference path is planned again from where we are; the tree
follows it as ever). The tree alone spaces landings only as far ahead as it
searches, and on a type whose runway stays busy ~80 s after a landing
(companion.aircraft.Performance.landing_spacing_s) the arrivals reached the
final 10-35 s apart and went around.

Others' times to the threshold are judged from where they are in the
pattern (Airport.judged_eta), ours along our own reference, which knows our
extension.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..types import Agent

SEQUENCING_LEGS = ("arrival", "crossover", "entry45", "downwind")   # where a downwind can still be extended
ARRIVAL_LEGS = ("arrival", "crossover", "entry45")
TOLERANCE_S = 10.0      # a deficit this small is not worth a new reference


class Sequencer:
    """One aircraft's downwind extension for spacing, over one approach."""

    def __init__(self, max_extension_m: float):
        self.max_extension = max_extension_m
        self.extension = 0.0

    def reset(self) -> None:
        """A new pattern (a go-around): spacing starts afresh."""
        self.extension = 0.0

    def update(self, ctx, ego: Agent, others, gap_s: float) -> str | None:
        """Extend our downwind if we would land inside `gap_s` behind the
        aircraft ahead; the event to log, or None."""
        if gap_s <= 0 or self.extension >= self.max_extension - 1.0:
            return None
        path = ctx.reference_path(ego)
        k = ctx.progress(ego)
        leg = path.leg_at(k)
        if leg not in SEQUENCING_LEGS:
            return None
        rollout = np.flatnonzero(path.leg[k:] == path.leg_names.index("rollout")) \
            if "rollout" in path.leg_names else ()
        mine = float(path.time[k + rollout[0] if len(rollout) else -1] - path.time[k])
        runway = ctx.runway(ego)
        rules = ctx.rules_of(ego.id)
        ahead = [(mine - ctx.airport.judged_eta(runway, o.state, rules), o.id) for o in others
                 if o.airborne and o.goal == ego.goal]
        ahead = [(g, who) for g, who in ahead if g >= 0.0]
        if not ahead:
            return None
        gap, who = min(ahead)
        deficit = gap_s - gap
        if deficit < TOLERANCE_S:
            return None
        # a longer downwind adds its length twice: out along the downwind and back along the final
        extra = min(deficit * rules.pattern_speed / 2.0, self.max_extension - self.extension)
        self.extension += extra
        longer = replace(rules, base_extension=rules.base_extension + self.extension)
        skip = ARRIVAL_LEGS if leg == "downwind" else ()
        ctx.set_reference_path(ego.id, ctx.airport.pattern_path(runway, ego.state, longer, skip_legs=skip))
        return (f"sequencing: {gap:.0f} s behind {who} (spacing {gap_s:.0f} s): downwind extended "
                f"{self.extension:.0f} m")
