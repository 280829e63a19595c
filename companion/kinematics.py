"""Coordinated-turn kinematics in closed form: the one motion model.

Used by the motion primitives, the kinematic SITL world and the reference
path builder, so that a primitive planned is the primitive flown. A
coordinated turn at bank phi has turn rate omega = g*tan(phi)/V_h, where V_h
is the horizontal part of the true airspeed. Positions are east/north (m);
headings compass (rad); positive omega turns right (clockwise).
"""
from __future__ import annotations

import math

import numpy as np

from .units import G

_STRAIGHT = 1e-9


def turn_rate(horizontal_speed, bank):
    return G * np.tan(bank) / np.maximum(horizontal_speed, 1e-6)


def arc_offsets(horizontal_speed, omega, t):
    """Body-frame (forward, right) displacement after flying t seconds at
    constant horizontal speed and turn rate. Broadcasts over all arguments."""
    vh = np.asarray(horizontal_speed, dtype=float)
    w = np.asarray(omega, dtype=float)
    t = np.asarray(t, dtype=float)
    straight = np.abs(w) < _STRAIGHT
    w_safe = np.where(straight, 1.0, w)
    fwd = np.where(straight, vh * t, vh / w_safe * np.sin(w_safe * t))
    right = np.where(straight, 0.0, vh / w_safe * (1.0 - np.cos(w_safe * t)))
    return fwd, right


def body_to_local(heading, fwd, right):
    """Rotate body-frame (forward, right) offsets into (east, north)."""
    s, c = np.sin(heading), np.cos(heading)
    return fwd * s + right * c, fwd * c - right * s


def advance(east, north, heading, horizontal_speed, omega, dt, wind_en=(0.0, 0.0)):
    """Position and heading after dt seconds of a constant-rate turn in a
    steady wind (the air mass drifts with the wind)."""
    fwd, right = arc_offsets(horizontal_speed, omega, dt)
    de, dn = body_to_local(heading, fwd, right)
    return (east + de + wind_en[0] * dt, north + dn + wind_en[1] * dt,
            heading + omega * dt)


def advance_scalar(east: float, north: float, heading: float, horizontal_speed: float,
                   omega: float, dt: float, wind_en=(0.0, 0.0)) -> tuple[float, float, float]:
    """`advance` for plain floats (the per-tick loops of the kinematic world
    and the path builder), ~10x faster than the array version."""
    if abs(omega) > _STRAIGHT:
        r = horizontal_speed / omega
        east += r * (math.cos(heading) - math.cos(heading + omega * dt))
        north += r * (math.sin(heading + omega * dt) - math.sin(heading))
    else:
        east += horizontal_speed * dt * math.sin(heading)
        north += horizontal_speed * dt * math.cos(heading)
    return east + wind_en[0] * dt, north + wind_en[1] * dt, heading + omega * dt
