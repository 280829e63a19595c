"""The endpoint's parameters: a typed table (name -> value, its bounds, its
MAVLink type), the ones an ArduPlane-like endpoint has, and the parameter
protocol over them (PARAM_REQUEST_LIST/READ, PARAM_SET); a value set goes to
the autopilot."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from companion.link.mavlink import ML, PLANE_MODES
from sitl.mavlink.endpoint.config import finite


@dataclass
class Parameter:
    value: float
    low: float
    high: float
    integer: bool = False            # sent as INT32, set as an int
    read_only: bool = False          # answered, never set (as ArduPilot's SYSID_THISMAV over this link)

    def accepts(self, value) -> bool:
        return finite(value) and self.low <= value <= self.high and not self.read_only

    @property
    def mav_type(self) -> int:
        return ML.MAV_PARAM_TYPE_INT32 if self.integer else ML.MAV_PARAM_TYPE_REAL32


class ParameterTable:
    """Parameters by name, in the order they are listed (PARAM_VALUE's index)."""

    def __init__(self, entries: dict[str, Parameter]):
        self._entries = dict(entries)
        self.names = list(self._entries)

    def __getitem__(self, name: str) -> Parameter:
        return self._entries[name]

    def __contains__(self, name: str) -> bool:
        return name in self._entries

    def __iter__(self):
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def set(self, name: str, value: float) -> bool:
        """True if taken: finite, within bounds and writable."""
        p = self._entries[name]
        if not p.accepts(value):
            return False
        p.value = int(value) if p.integer else float(value)
        return True


def endpoint_parameters(vehicle, sysid: int, icao: int, config) -> ParameterTable:
    """What the endpoint answers for, from the vehicle's limits and the
    endpoint's configuration (sitl.mavlink.endpoint.EndpointConfig)."""
    lim = vehicle.params.limits
    P = Parameter
    return ParameterTable({
        "AIRSPEED_MIN": P(lim.airspeed_min, 5.0, 100.0),
        "AIRSPEED_MAX": P(lim.airspeed_max, 5.0, 150.0),
        "AIRSPEED_CRUISE": P(lim.airspeed_cruise, 5.0, 150.0),
        "ROLL_LIMIT_DEG": P(math.degrees(lim.roll_limit), 5.0, 80.0),
        "WP_LOITER_RAD": P(lim.loiter_radius, 10.0, 5000.0),
        "RTL_ALTITUDE": P(lim.rtl_altitude_agl, 10.0, 5000.0),
        "ARMING_CHECK": P(0, 0, 1 << 20, integer=True),
        "SYSID_THISMAV": P(sysid, 1, 255, integer=True, read_only=True),
        "ADSB_TYPE": P(1, 0, 10, integer=True),
        "ADSB_ICAO_ID": P(icao, 0, 0xFFFFFF, integer=True),
        "AVD_ENABLE": P(0, 0, 1, integer=True),
        # the companion watchdog, as params/ardupilot/companion_watchdog.lua gives ArduPlane
        "CWD_ENABLE": P(1 if config.watchdog_s > 0 else 0, 0, 1, integer=True),
        "CWD_TIMEOUT": P(config.watchdog_s if config.watchdog_s > 0 else 5.0, 0.1, 600.0),
        "CWD_ACTION": P(PLANE_MODES["LOITER"], 0, 30, integer=True),
        "CWD_COMPID": P(ML.MAV_COMP_ID_ONBOARD_COMPUTER, 1, 255, integer=True),
        "CWD_SYSID": P(0, 0, 255, integer=True),
        "MIS_RESTART": P(config.mis_restart, 0, 1, integer=True),
        # ArduPlane's, as the companion's pre-flight check reads them (their effects are the defaults here)
        "GUIDED_P": P(5000.0, 0.0, 100000.0),     # cd of bank per rad of heading error
        "ARSPD_TYPE": P(100, 0, 200, integer=True),
        "ARSPD_USE": P(1, 0, 2, integer=True),
        "FLTMODE_GCSBLOCK": P(0, 0, 1 << 20, integer=True),
        "TECS_LAND_ARSPD": P(vehicle.params.approach.approach_speed, -1.0, 100.0),
    })


class Parameters:
    """The endpoint's parameters (a part of VehicleEndpoint, over its state)."""

    def _param_value(self, name: str) -> None:
        p, names = self.params[name], self.params.names
        self.mav.param_value_send(name.encode(), float(p.value), p.mav_type, len(names), names.index(name))

    def _on_PARAM_REQUEST_LIST(self, msg, peer) -> None:
        for name in self.params:
            self._param_value(name)

    def _on_PARAM_REQUEST_READ(self, msg, peer) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if msg.param_index >= 0:
            if msg.param_index < len(self.params):
                self._param_value(self.params.names[msg.param_index])
        elif name in self.params:
            self._param_value(name)

    def _on_PARAM_SET(self, msg, peer) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if name not in self.params:
            self._send_status(ML.MAV_SEVERITY_WARNING, f"Unknown parameter {name}"[:50])
            return
        if self.params.set(name, msg.param_value):
            self._apply_params()
        self._param_value(name)                 # the (possibly unchanged) value, as ArduPilot replies

    def _apply_params(self) -> None:
        ap = self.vehicle.autopilot
        lim = replace(ap.p.limits,
                      airspeed_min=float(self.params["AIRSPEED_MIN"].value),
                      airspeed_max=float(self.params["AIRSPEED_MAX"].value),
                      airspeed_cruise=float(self.params["AIRSPEED_CRUISE"].value),
                      roll_limit=math.radians(self.params["ROLL_LIMIT_DEG"].value),
                      loiter_radius=float(self.params["WP_LOITER_RAD"].value),
                      rtl_altitude_agl=float(self.params["RTL_ALTITUDE"].value))
        ap.p = replace(ap.p, limits=lim)
        ap.mis_restart = int(self.params["MIS_RESTART"].value)
