"""The runway sequence, kept beyond the tree's horizon with 360s.

The tree spaces landings only as far ahead as it searches (a few 20-s
moves), and arrivals reach the final 8-35 s apart, where a landing c172p
holds the runway for about 55 s. Pattern pilots set the spacing further
out, on the arrival legs; this does it the same way for a planner-flown
aircraft. At each decision it orders the aircraft bound for its runway by
their time to the threshold along the published pattern from where each
was first seen (the path the planner assumes for others), from their
progress along it. The ego judges itself on its own such path, not on the
one it flies with its 360s, so every aircraft judges everyone alike and
they agree on the order (ties, rare in seconds of flight, go to the lower
id; a companion knows itself by its own id and the others by their ICAO
addresses, so its tie-break is its own), and on the chain of
landing slots a landing gap apart that follows from it. An aircraft in its
360 keeps its place along its path while the time passes, so the ones
behind it wait too. One whose slot is at least half a 360 later than it
would arrive, still on an arrival leg, flies a 360 to the pattern side: its
reference path gets the orbit, which the tree then follows. At most
`max_orbits` per arrival; after that, and for smaller delays, the tree's
landing gap and the go-around remain.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..airspace.refpath import ReferencePath
from ..sorts import PlanningContext
from ..sorts import SequencingParams
from ..types import Agent, Scene
from ..units import G

ARRIVAL_LEGS = ("arrival", "crossover", "entry45")   # where a 360 is flown; not in the pattern itself
ORBIT_LEG = "orbit"
# no 360 lower than this below pattern altitude: one begun at 120 ft AGL after a go-around, at 30 degrees
# of bank, flew into the ground on seed 91
ORBIT_BELOW_PATTERN_M = 300 * 0.3048
ORBIT_EVENT = "360 for spacing"        # how the pilot tells it (a replay flies the 360 where it reads this)
ORBIT_DONE = "360 done: back on the path"


def time_to_threshold(path: ReferencePath, index: int) -> float:
    """Seconds along `path` from `index` to its threshold (where it rolls out)."""
    end = len(path.points) - 1
    if "rollout" in path.leg_names:
        rolls = np.flatnonzero(path.leg == path.leg_names.index("rollout"))
        end = int(rolls[0]) if len(rolls) else end
    return max(float(path.time[end] - path.time[min(index, end)]), 0.0)


def with_orbit(path: ReferencePath, index: int, agent: Agent, bank: float, side: int) -> ReferencePath:
    """`path` from `index` on, after a 360 from where the agent is: a circle at
    `bank` and the path's speed there, turning left for `side` +1 (left
    traffic), right for -1, at the path's altitude there."""
    s = agent.state
    speed = float(path.speed[index])
    radius = speed * speed / (G * math.tan(bank))
    turn = -float(side)                                  # +1: clockwise (a right turn)
    steps = max(int(math.ceil(2 * math.pi * radius / speed)), 8)    # about one point a second
    theta = np.linspace(0.0, 2 * math.pi, steps + 1)[:-1]
    heading = s.heading + turn * theta
    # the centre is abeam the start, on the side of the turn
    ce = s.east + radius * math.cos(s.heading) * turn
    cn = s.north - radius * math.sin(s.heading) * turn
    east = ce - radius * np.cos(heading) * turn
    north = cn + radius * np.sin(heading) * turn
    orbit = np.column_stack([east, north, np.full(steps, path.points[index, 2])])
    names = path.leg_names if ORBIT_LEG in path.leg_names else path.leg_names + (ORBIT_LEG,)
    legs = np.concatenate([np.full(steps, names.index(ORBIT_LEG)), path.leg[index:]])
    return ReferencePath(np.vstack([orbit, path.points[index:]]),
                         np.concatenate([np.full(steps, speed), path.speed[index:]]), legs, names, path.runway)


@dataclass(frozen=True)
class Orbit:
    """A 360 under way: the path it interrupted, and when it is over."""
    path: ReferencePath
    index: int                 # where along `path` it began (the path resumes there)
    ends_at: float             # vehicle s


class Sequencer:
    """One aircraft's part in the sequence (its pilot asks before each
    scheduled decision). It only looks at the planner's progress along the
    paths, so a decision without a 360 is the one it would have been. A 360
    lasts its time on the vehicle clock, then the path it interrupted
    resumes (progress along a circle flown a little off the planned one
    can lag behind the aircraft, and the circle would be flown again)."""

    def __init__(self, rules: SequencingParams, ctx: PlanningContext, ident: str, side: int):
        self.rules = rules
        self.ctx = ctx
        self.id = ident                   # the ego's
        self.side = side
        self.orbits = 0                   # 360s flown for spacing on this arrival
        self.orbit: Orbit | None = None   # the one under way
        # each aircraft's published pattern and progress along it, the ego's own too (not the path
        # it flies, which has its 360s): what every aircraft can judge of every other from positions
        self._paths: dict[str, ReferencePath] = {}
        self._hints: dict[str, int] = {}

    def new_arrival(self) -> None:
        """A new pattern (a go-around): new 360s allowed. The ego's published
        path is kept: it is renewed as everyone else's is, when the ego has
        flown past the threshold (as the others see it, so all judge it alike)."""
        self.orbits = 0
        self.orbit = None

    def eta(self, agent: Agent) -> float | None:
        """Seconds to the threshold along the agent's published pattern from
        where it was first seen (or began a new one), from its progress; None
        once it is past the threshold low (it has landed, though a receiver
        may still take it for airborne while it rolls out fast)."""
        path = self._paths.get(agent.id)
        if path is None or path.runway != agent.goal:
            path = self._publish(agent)
        k = self.ctx.reference.locate(agent.state, path, self._hints.get(agent.id))
        if path.leg_at(k) == "rollout":
            if agent.state.alt - self.ctx.airport.field_elevation < self.ctx.params.guard.ignore_below_m:
                self._hints[agent.id] = k
                return None
            path = self._publish(agent)          # flown past the threshold and up: it went round, a new one
            k = self.ctx.reference.locate(agent.state, path, None)
        self._hints[agent.id] = k
        return time_to_threshold(path, k)

    def _publish(self, agent: Agent) -> ReferencePath:
        """The published pattern for everyone, the ego too (its own may be a
        type's wider one), from where the agent is: every aircraft judges
        every other alike."""
        path = self.ctx.airport.pattern_path(self.ctx.runway(agent), agent.state, self.ctx.rules)
        self._paths[agent.id] = path
        self._hints.pop(agent.id, None)
        return path

    def delay_needed(self, scene: Scene, others: list[Agent] | None = None) -> tuple[float, str] | None:
        """(seconds, who): the delay the ego needs to land a landing gap after
        the aircraft just ahead of it in the order of arrival at its runway,
        that one's own needed delay included (each slot is the later of its
        time to the threshold and a gap after the slot before: everyone works
        out the same chain from the same positions); None if it is first.
        `others`: every aircraft known (default the scene's, which may hold
        only the nearest few)."""
        ego, gap = scene.ego, self.ctx.params.landing_gap_s
        others = scene.others if others is None else others
        etas = ((self.eta(a), a.id) for a in (ego, *others)
                if a is ego or (a.airborne and a.goal == ego.goal and a.id != ego.id))
        order = sorted((eta, who) for eta, who in etas if eta is not None)
        slot, ahead = -math.inf, None
        for eta, who in order:
            slot = max(eta, slot + gap)
            if who == ego.id:
                return None if ahead is None else (slot - eta, ahead)
            ahead = who
        return None

    def check(self, scene: Scene, others: list[Agent] | None = None) -> str | None:
        """What the sequence asks now, as an event: a 360 begun (ORBIT_EVENT)
        while still arriving, when the delay the ego needs is at least half
        the 360's time (less is left to the tree's landing gap), or the one
        under way over (ORBIT_DONE); None if nothing. `others` as in
        delay_needed."""
        ctx, ego = self.ctx, scene.ego
        need = self.delay_needed(scene, others)  # every time: the progress along the paths moves on
        if self.orbit is not None:
            if scene.time + 1e-9 < self.orbit.ends_at:
                return None
            self.end_orbit()
            return ORBIT_DONE
        if self.orbits >= self.rules.max_orbits or need is None:
            return None
        if ctx.reference_path(ego).leg_at(ctx.progress(ego, keep=False)) not in ARRIVAL_LEGS:
            return None
        if ego.state.alt < ctx.airport.pattern_altitude - ORBIT_BELOW_PATTERN_M:
            return None                       # low (a new pattern just after a go-around): no turning circle
        if need[0] < 0.5 * self.orbit_time(scene):
            return None
        self.fly_orbit(scene)
        return f"{ORBIT_EVENT} ({need[0]:.0f} s of delay needed behind {need[1]})"

    def orbit_time(self, scene: Scene) -> float:
        """Seconds a 360 from here takes (at the path's speed here)."""
        path = self.ctx.reference_path(scene.ego)
        speed = float(path.speed[self.ctx.progress(scene.ego, keep=False)])
        return 2 * math.pi * speed / (G * math.tan(self.rules.bank))

    def fly_orbit(self, scene: Scene) -> None:
        """The ego's reference path from here: the 360, then the rest of it
        (a replay calls this, and end_orbit, where the flight's events say)."""
        ctx, ego = self.ctx, scene.ego
        path = ctx.reference_path(ego)
        k = ctx.progress(ego, keep=False)
        orbit = with_orbit(path, k, ego, self.rules.bank, self.side)
        ctx.set_reference_path(self.id, orbit, progress=0)
        n = int(np.count_nonzero(orbit.leg == orbit.leg_names.index(ORBIT_LEG)))
        self.orbit = Orbit(path, k, scene.time + float(orbit.time[n]))
        self.orbits += 1

    def end_orbit(self) -> None:
        if self.orbit is not None:
            self.ctx.set_reference_path(self.id, self.orbit.path, progress=self.orbit.index)
            self.orbit = None
