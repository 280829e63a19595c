"""The paper's ablation (§Ablation): a myopic blend with no search,
a* = argmax_a lambda*p_r(s, a) + (1 - lambda)*p_s(s, a), lambda = 0.3.

As in the paper (and the reference code) nothing is pruned: the ablation
shows what the tree search adds.
"""
from __future__ import annotations

import numpy as np

from ..types import Scene
from .base import Decision, RootSummary, timer
from .context import PlanningContext, check_scene


class AblationPlanner:
    name = "ablation"
    guarded = True                 # flown with the guard between decisions
    decision_interval_s = None     # decides once a primitive (20 s)

    def __init__(self, ctx: PlanningContext):
        self.ctx = ctx
        self.lam = ctx.params.ablation_lambda

    def decide(self, scene: Scene, budget_s: float | None = None) -> Decision:
        t0 = timer()
        check_scene(scene, self.ctx)
        pos, _, p_r = self.ctx.reference_prior(scene.ego, scene.wind_en)
        p_s = self.ctx.social.action_distributions(scene, [0], pos[None])[0]
        score = self.lam * p_r + (1.0 - self.lam) * p_s
        a = int(np.argmax(np.where(self.ctx.primitives.flyable, score, -np.inf)))
        root = RootSummary.of(np.zeros(len(score)), score, p_s, p_r, np.ones(len(score), bool))
        return Decision(a, timer() - t0, 0, float(score[a]), root=root)
