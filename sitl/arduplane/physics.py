"""ArduPilot's JSON physics interface (libraries/SITL/SIM_JSON.cpp), our side.

The firmware sends one binary servo frame per physics step and waits for our
answer, a JSON line with the state after that step; its clock is the
`timestamp` we send, so it runs in lockstep with the world. Positions are
north/east/down metres from the firmware's home (`--home`), converted as
ArduPilot's own Location does (a flat-earth scale of 1.113e-2 m per 1e-7
degree, longitude scaled by the cosine of the mean latitude), so that the
latitude and longitude the firmware computes are the model's own.
"""
from __future__ import annotations

import math
import re
import select
import socket
import struct
from dataclasses import dataclass
from pathlib import Path

LATLON_TO_M = 0.011131884502145034     # ArduPilot's LOCATION_SCALING_FACTOR, m per 1e-7 deg
_SERVO16 = struct.Struct("<HHI16H")
_SERVO32 = struct.Struct("<HHI32H")
MAGIC16, MAGIC32 = 18458, 29569


@dataclass(frozen=True)
class ServoFrame:
    rate_hz: int            # the physics rate the firmware asks for (we step our own)
    count: int              # frames since the firmware started
    pwm: tuple[int, ...]    # microseconds per output channel, SERVO1 first; 0 = not driven


# ArduPilot's SRV_Channel functions the c172p's controls are wired to
AILERON, ELEVATOR, RUDDER, THROTTLE, FLAP, FLAP_AUTO = 4, 19, 21, 70, 2, 3
_DEFAULT_FUNCTIONS = {1: AILERON, 2: ELEVATOR, 3: THROTTLE, 4: RUDDER}     # ArduPlane's own defaults
_FUNCTION_LINE = re.compile(r"^\s*SERVO(\d+)_FUNCTION[\s,]+(-?\d+)", re.MULTILINE)


@dataclass(frozen=True)
class ServoMap:
    """Which output channel drives which control, as the firmware's
    SERVOn_FUNCTION parameters say; PWM read as ArduPilot's own physics
    backends read it: a surface (pwm - 1500) / 500, the throttle and the flaps
    (pwm - 1000) / 1000. Reversals are the firmware's (SERVOn_REVERSED)."""
    channels: dict             # function -> 0-based channel index

    @staticmethod
    def from_defaults(files) -> "ServoMap":
        functions = dict(_DEFAULT_FUNCTIONS)
        for f in files:                          # later files win, as in the firmware
            for n, fn in _FUNCTION_LINE.findall(Path(f).read_text()):
                functions[int(n)] = int(fn)
        channels = {}
        for n, fn in sorted(functions.items()):
            channels.setdefault(FLAP if fn == FLAP_AUTO else fn, n - 1)
        return ServoMap(channels)

    def _read(self, pwm, function: int, surface: bool) -> float:
        i = self.channels.get(function)
        if i is None or i >= len(pwm) or pwm[i] == 0:
            return 0.0                           # not wired, or not driven yet
        x = (pwm[i] - 1500) / 500.0 if surface else (pwm[i] - 1000) / 1000.0
        return min(max(x, -1.0 if surface else 0.0), 1.0)

    def controls(self, pwm):
        from sitl.vehicle.jsbsim_fdm import Controls
        return Controls(aileron=self._read(pwm, AILERON, True), elevator=self._read(pwm, ELEVATOR, True),
                        rudder=self._read(pwm, RUDDER, True), throttle=self._read(pwm, THROTTLE, False),
                        flaps=self._read(pwm, FLAP, False))


def decode_servos(data: bytes) -> ServoFrame | None:
    """A servo frame, or None for a datagram that is not one."""
    if len(data) >= _SERVO32.size and struct.unpack_from("<H", data)[0] == MAGIC32:
        magic, rate, count, *pwm = _SERVO32.unpack_from(data)
    elif len(data) >= _SERVO16.size and struct.unpack_from("<H", data)[0] == MAGIC16:
        magic, rate, count, *pwm = _SERVO16.unpack_from(data)
    else:
        return None
    return ServoFrame(rate, count, tuple(pwm))


def ned_from_home(lat: float, lon: float, alt: float, home: tuple[float, float, float]) -> tuple[float, float, float]:
    """North, east, down metres of a geodetic point from home, as ArduPilot's
    Location::get_distance_NED computes them."""
    lat0, lon0, alt0 = home
    north = (lat - lat0) * 1e7 * LATLON_TO_M
    east = (lon - lon0) * 1e7 * LATLON_TO_M * max(math.cos(math.radians((lat + lat0) / 2)), 0.01)
    return north, east, alt0 - alt


# SIM_JSON.cpp reads vectors with sscanf("[%f, %f, %f]"): comma and space, no space after a colon
_STATE = ('\n{"timestamp":%.6f,"imu":{"gyro":[%.9g, %.9g, %.9g],"accel_body":[%.9g, %.9g, %.9g]},'
          '"position":[%.4f, %.4f, %.4f],"attitude":[%.9g, %.9g, %.9g],"velocity":[%.9g, %.9g, %.9g],'
          '"airspeed":%.9g}\n')


def state_message(t: float, gyro, accel_body, position_ned, euler, velocity_ned, airspeed: float) -> bytes:
    """The JSON line the firmware expects: body rates (rad/s), specific force
    in the body frame (m/s^2, an accelerometer's reading), NED position (m,
    to 0.1 mm) and velocity, roll/pitch/yaw (rad) and the airspeed its pitot
    sees (true airspeed: the SITL's sensor model converts it to the
    indicated one)."""
    return (_STATE % (t, *gyro, *accel_body, *position_ned, *euler, *velocity_ned, airspeed)).encode()


class PhysicsLink:
    """Our UDP socket for one firmware's JSON frames (its --sim-port-out)."""

    def __init__(self, host: str = "127.0.0.1"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.sock.setblocking(False)
        self.peer = None
        self.frames = 0
        self.ignored = 0            # datagrams that were not servo frames
        self.repeats = 0            # frames the firmware sent again while it waited for us
        self._last_count = None

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def receive(self, timeout_s: float) -> ServoFrame | None:
        """The next servo frame, or None after `timeout_s` of wall time. A
        firmware that waited too long re-sends its last frame (same count):
        only the newest waiting frame is answered."""
        frame = None
        ready, _, _ = select.select([self.sock], [], [], timeout_s)
        while ready:
            try:
                data, peer = self.sock.recvfrom(512)
            except BlockingIOError:
                break
            f = decode_servos(data)
            if f is None:
                self.ignored += 1
            elif f.count == self._last_count:
                self.repeats += 1           # answered already: a second answer would step twice
            else:
                frame, self.peer = f, peer
            ready, _, _ = select.select([self.sock], [], [], 0)
        if frame is not None:
            self.frames += 1
            self._last_count = frame.count
        return frame

    def send(self, message: bytes) -> None:
        if self.peer is not None:
            self.sock.sendto(message, self.peer)

    def close(self) -> None:
        self.sock.close()
