"""`sitl autotune`: ArduPlane's AUTOTUNE mode flown on an aircraft file's
model, as a pilot flies it: sharp full-stick roll reversals, then pitch
reversals, holding a steady throttle, while the firmware tunes its roll and
pitch rate loops. The stick is the SITL's RC input (UDP, 5501 + 10 I). At
the end the firmware has saved the gains; they are read back and printed as
lines for the aircraft's ArduPlane parameter file.
"""
from __future__ import annotations

import logging
import math
import socket
import struct
import time
from pathlib import Path

from companion import units
from companion.airspace.airport import Airport
from companion.types import AircraftState

from sitl.arduplane.firmware import ArduPlaneError
from sitl.arduplane.vehicle import ArduPlaneVehicle
from sitl.vehicle.aircraft_params import AircraftParams

log = logging.getLogger(__name__)
TUNED = ("RLL_RATE_FF", "RLL_RATE_P", "RLL_RATE_I", "RLL_RATE_D", "RLL_RATE_IMAX", "RLL2SRV_TCONST",
         "RLL2SRV_RMAX", "PTCH_RATE_FF", "PTCH_RATE_P", "PTCH_RATE_I", "PTCH_RATE_D", "PTCH_RATE_IMAX",
         "PTCH2SRV_TCONST", "PTCH2SRV_RMAX_UP", "PTCH2SRV_RMAX_DN")


class Sticks:
    """The SITL's RC input: 16 channels of PWM, sent at 50 Hz of sim time."""

    def __init__(self, instance: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.addr = ("127.0.0.1", 5501 + 10 * instance)
        # the SITL's own idle values (AP_RCProtocol_UDP): channel 5 and the mode switch (8) stay
        # where they are, or the switch's change would take the aircraft out of AUTOTUNE
        self.pwm = [1500, 1500, 1000, 1500, 1800, 1000, 1000, 1800] + [1500] * 8

    def set(self, roll: float = 0.0, pitch: float = 0.0, throttle: float = 0.0) -> None:
        """-1..1 stick (roll right, pitch back = nose up), throttle 0..1."""
        self.pwm[0] = int(1500 + 500 * roll)
        self.pwm[1] = int(1500 + 500 * pitch)          # RC2 as the firmware has it by default (not reversed)
        self.pwm[2] = int(1000 + 1000 * throttle)

    def send(self) -> None:
        self.sock.sendto(struct.pack("<16H", *self.pwm), self.addr)

    def close(self) -> None:
        self.sock.close()


def autotune(params: AircraftParams, airport: Airport, binary: Path, out_dir: Path | None, level: int,
             roll_s: float, pitch_s: float, throttle: float, report=print) -> dict[str, float]:
    """Fly the tune; returns the firmware's gains afterwards."""
    v = ArduPlaneVehicle("TUNE", params, airport, 1, settings=params.arduplane, binary=binary,
                         companion_url=None, lockstep=False, out_dir=out_dir)
    sticks = None
    try:
        alt = airport.field_elevation + units.ft_to_m(4000)
        v.start_air(AircraftState(0.0, 0.0, -6000.0, alt, 0.0, params.limits.airspeed_cruise), (0.0, 0.0), "FBWA")
        h = v.harness
        sticks = Sticks(v.instance)
        h.set_param("AUTOTUNE_LEVEL", level)
        h.set_mode("AUTOTUNE")
        t, dt = 0.0, 0.05
        total = roll_s + pitch_s
        wall0 = time.monotonic()
        seen = 0
        while t < total:
            # the pilot holds the height with the pitch stick between the reversals it is asked for
            hold = max(-0.6, min(0.6, 0.01 * (alt - v.state.alt) - 0.1 * v.state.climb_rate))
            if t < roll_s:              # full roll stick, reversed every 4 s
                phase = int(t / 4.0) % 2
                sticks.set(roll=1.0 if phase == 0 else -1.0, pitch=hold, throttle=throttle)
            else:                       # pitch reversals about the height-holding stick, every 2 s
                phase = int((t - roll_s) / 2.0) % 2
                sticks.set(pitch=max(-1.0, min(1.0, hold + (0.8 if phase == 0 else -0.8))), throttle=throttle)
            if round(t / dt) % 1 == 0:
                sticks.send()
            v.step(dt)
            t += dt
            for when, text in h.events[seen:]:
                report(f"  t={when:6.1f} s  {text}")
            seen = len(h.events)
            if round(t / dt) % 20 == 0:
                log.debug("t=%.0f mode %s alt %.0f roll %.0f pitch %.0f cas %.0f kt", t, h.mode, v.state.alt - airport.field_elevation, math.degrees(v.sample.roll),
                          math.degrees(v.sample.pitch), units.mps_to_kt(v.sample.cas))
            if v.crash is not None:
                raise ArduPlaneError(f"the aircraft crashed during the tune: {v.crash.reason}")
            if abs(t - 3.9) < dt / 2 and abs(math.degrees(v.sample.roll)) < 10:
                raise ArduPlaneError("the firmware does not follow the RC input (no bank after 4 s of full "
                                     f"roll stick on UDP port {sticks.addr[1]})")
        sticks.set(throttle=throttle)
        sticks.send()
        h.set_mode("FBWA")                # leaving AUTOTUNE saves the gains
        for _ in range(40):
            v.step(dt)
        for name in TUNED:
            h.ask_param(name)
        for _ in range(40):
            v.step(dt)
        gains = {k: h.params[k] for k in TUNED if k in h.params}
        report(f"autotune: {total:.0f} s flown in {time.monotonic() - wall0:.0f} s wall; "
               f"{len(gains)} of {len(TUNED)} gains read back")
        return gains
    finally:
        if sticks is not None:
            sticks.close()
        v.close()


def parm_lines(gains: dict[str, float]) -> str:
    return "".join(f"{k:<18}{_fmt(v)}\n" for k, v in gains.items())


def _fmt(x: float) -> str:
    return f"{x:.6g}" if math.isfinite(x) else "nan"
