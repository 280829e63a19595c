"""Flying a waypoint route: the one leg-following law.

A route is a list of waypoints, each ending a named leg with the altitude to
reach and the speed to fly on it. `RouteFollower` turns an aircraft's state
into the commands a pilot gives: intercept the current leg (45 degrees at
the intercept distance), anticipate the turn onto the next leg by
R*tan(dpsi/2), follow the leg's straight-line altitude profile. The
reference-path builder flies it with the coordinated-turn model
(`fly_route`); the SITL's pattern pilots fly it as guided targets.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import units
from ..kinematics import advance_scalar
from .refpath import ReferencePath
from ..types import AircraftState

LEG_NAMES = ("arrival", "crossover", "entry45", "downwind", "base", "final", "rollout",
             "upwind", "crosswind", "departure")


@dataclass(frozen=True)
class Waypoint:
    east: float
    north: float
    alt: float      # m MSL to be at when reaching it
    leg: str        # name of the leg that ends here
    speed: float    # m/s flown on the leg that ends here


@dataclass(frozen=True)
class LegCommand:
    heading: float      # rad, heading to hold now
    turn_rate: float    # rad/s a pilot would turn at now (gain 0.5/s, bank-limited)
    altitude: float     # m MSL on the leg's profile now
    climb_rate: float   # m/s toward it (gain 0.2/s, rate-limited)
    speed: float        # m/s
    leg: str


class RouteFollower:
    def __init__(self, route: list[Waypoint], start_east: float, start_north: float,
                 start_alt: float, max_bank: float, max_climb_rate: float,
                 intercept_distance: float):
        if not route:
            raise ValueError("a route needs at least one waypoint")
        self.route = route
        self.index = 0
        self._prev = (start_east, start_north, start_alt)
        self.tan_bank = math.tan(max_bank)
        self.max_climb_rate = max_climb_rate
        self.intercept_distance = intercept_distance

    @property
    def done(self) -> bool:
        return self.index >= len(self.route)

    @property
    def leg(self) -> str:
        return self.route[min(self.index, len(self.route) - 1)].leg

    def command(self, east: float, north: float, alt: float, heading: float) -> LegCommand | None:
        """Commands for the current leg, after moving on past legs whose end
        (less the turn anticipation) has been reached; None when done."""
        while self.index < len(self.route):
            wp = self.route[self.index]
            pe, pn, prev_alt = self._prev
            le, ln = wp.east - pe, wp.north - pn
            leg_len = math.hypot(le, ln)
            leg_brg = math.atan2(le, ln) if leg_len > 1e-6 else heading
            ua_e, ua_n = math.sin(leg_brg), math.cos(leg_brg)
            re, rn = east - pe, north - pn
            along = re * ua_e + rn * ua_n
            xte = re * ua_n - rn * ua_e                      # positive right of the leg
            v = wp.speed
            lead = 0.0
            if self.index + 1 < len(self.route):
                nxt = self.route[self.index + 1]
                nb = math.atan2(nxt.east - wp.east, nxt.north - wp.north)
                dpsi = abs(units.wrap_pi(nb - leg_brg))
                radius = v * v / (units.G * self.tan_bank)
                lead = radius * (math.tan(dpsi / 2.0) if dpsi < math.radians(120) else 1.0)
            if along >= leg_len - lead:
                self._prev = (wp.east, wp.north, wp.alt)
                self.index += 1
                continue
            psi_cmd = leg_brg - math.atan(xte / self.intercept_distance)
            err = units.wrap_pi(psi_cmd - heading)
            omega_max = units.G * self.tan_bank / v
            omega = max(-omega_max, min(omega_max, 0.5 * err))
            frac = min(max(along / leg_len, 0.0), 1.0) if leg_len > 1e-6 else 1.0
            alt_cmd = prev_alt + frac * (wp.alt - prev_alt)
            w = max(-self.max_climb_rate, min(self.max_climb_rate, (alt_cmd - alt) / 5.0))
            return LegCommand(psi_cmd, omega, alt_cmd, w, v, wp.leg)
        return None


def fly_route(route: list[Waypoint], start: AircraftState, max_bank: float, max_climb_rate: float,
              intercept_distance: float, runway: str = "", dt: float = 1.0,
              max_time: float = 3600.0) -> ReferencePath:
    """Fly a route with the coordinated-turn model from `start`; the flown
    track is the reference path (corners become real turns)."""
    follower = RouteFollower(route, start.east, start.north, start.alt, max_bank,
                             max_climb_rate, intercept_distance)
    e, n, z, psi = start.east, start.north, start.alt, start.heading
    pts, spd, legs = [(e, n, z)], [route[0].speed], [LEG_NAMES.index(route[0].leg)]
    t = 0.0
    while t < max_time:
        cmd = follower.command(e, n, z, psi)
        if cmd is None:
            break
        vh = math.sqrt(max(cmd.speed ** 2 - cmd.climb_rate ** 2, 1.0))
        e, n, psi = advance_scalar(e, n, psi, vh, cmd.turn_rate, dt)
        z += cmd.climb_rate * dt
        t += dt
        pts.append((e, n, z))
        spd.append(cmd.speed)
        legs.append(LEG_NAMES.index(cmd.leg))
    return ReferencePath(np.array(pts), np.array(spd), np.array(legs), LEG_NAMES, runway)
