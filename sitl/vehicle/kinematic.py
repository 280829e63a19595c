"""Kinematic aircraft: tracks guided targets with the primitive dynamics.

Airspeed changes at once; the climb rate is held until the target altitude
is reached; the heading turns toward its target at the commanded lateral-
acceleration limit (a coordinated turn at bank atan(a/g)). Each tick is
integrated in closed form, so a primitive flown through the
PrimitiveExecutor ends exactly where the planner predicted.
"""
from __future__ import annotations

import math

from companion.kinematics import advance_scalar
from companion.types import AircraftState, GuidedTargets
from companion.units import wrap_2pi, wrap_pi


class KinematicAircraft:
    kind = "kinematic"

    def __init__(self, state: AircraftState):
        self.state = state
        self.targets: GuidedTargets | None = None

    def set_targets(self, targets: GuidedTargets | None) -> None:
        self.targets = targets

    def step(self, dt: float, wind_en=(0.0, 0.0)) -> AircraftState:
        s, tg = self.state, self.targets
        if tg is None:      # no targets yet: hold speed, heading and altitude
            tg = GuidedTargets(s.airspeed, 0.0, s.alt, s.heading, 0.0)
        v = tg.airspeed
        w = max(-tg.climb_rate, min(tg.climb_rate, (tg.altitude - s.alt) / dt))
        vh = math.sqrt(max(v * v - w * w, 1e-6))
        err = wrap_pi(tg.heading - s.heading)
        omega_max = tg.lateral_accel / vh
        omega = err / dt if abs(err) <= omega_max * dt else math.copysign(omega_max, err)
        e, n, psi = advance_scalar(s.east, s.north, s.heading, vh, omega, dt, wind_en)
        self.state = AircraftState(s.t + dt, float(e), float(n), s.alt + w * dt,
                                   float(wrap_2pi(psi)), v, w, omega)
        return self.state
