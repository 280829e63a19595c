"""Planner decision latency on realistic closed-loop arrivals.

N agents start on the 10-km ring (fixed seed) and each flies the primitive
its own planner chooses (primitives are flown exactly, as in the kinematic
world), until they land or leave. Every decision is timed.
"""
from __future__ import annotations

import math
import platform

import numpy as np

from ..airspace.airport import Airport, PatternRules
from ..airspace.arrivals import ring_arrival, ring_bearings
from .latency import percentile_ms
from ..sorts import CostMap
from ..sorts import PlannerParams, PlanningContext, make_planner
from ..types import Agent, Scene
from .. import units


def closed_loop_latency(airport: Airport, rules: PatternRules, params: PlannerParams,
                        costmap: CostMap, planner: str, agents: int, decisions: int,
                        seed: int) -> list[float]:
    prims = params.primitives
    runway = airport.active_runway((0.0, 0.0))
    times: list[float] = []
    episode = 0
    while len(times) < decisions:
        rng = np.random.default_rng([seed, episode])
        episode += 1
        fleet = {}
        for i, b in enumerate(ring_bearings(rng, agents, math.radians(30))):
            st = ring_arrival(airport, b, 10000.0, units.ft_to_m(rng.uniform(1300, 1700)),
                              units.kt_to_mps(100))
            ctx = PlanningContext(params, airport, rules, costmap)
            fleet[f"A{i + 1}"] = [make_planner(planner, ctx), Agent(f"A{i + 1}", st, runway.ident)]
        for _ in range(60):
            if not fleet or len(times) >= decisions:
                break
            moves = {}
            for ident, (pl, agent) in fleet.items():
                others = tuple(a for k, (_, a) in fleet.items() if k != ident)
                d = pl.decide(Scene(agent.state.t, agent, others))
                times.append(d.elapsed_s * 1000.0)
                moves[ident] = d.action
            for ident, a in moves.items():
                pl, agent = fleet[ident]
                s = agent.state
                pos, _ = prims.rollout(s.east, s.north, s.alt, s.heading)
                fleet[ident][1] = Agent(ident, prims.end_state(a, s), agent.goal, pos[0, a])
                landed = runway.gate_crossing(pos[0, a][None], rules.gate, airport.field_elevation)[0]
                if landed or math.hypot(pos[0, a, -1, 0], pos[0, a, -1, 1]) > 12000:
                    del fleet[ident]
    return times[:decisions]


def bench_report(times_by_case: dict[str, list[float]], params: PlannerParams) -> dict:
    out = {"machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
           "simulations": params.mcts.simulations, "threads": 1, "cases": {}}
    for name, t in times_by_case.items():
        a = np.array(t)
        out["cases"][name] = {"decisions": len(a), "p50_ms": percentile_ms(a, 50), "p90_ms": percentile_ms(a, 90),
                              "p99_ms": percentile_ms(a, 99),
                              "max_ms": round(float(a.max()), 2), "mean_ms": round(float(a.mean()), 2)}
    return out
