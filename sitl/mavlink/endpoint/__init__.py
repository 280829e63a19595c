"""The MAVLink endpoint of one simulated aircraft, acting as ArduPlane does.

What it implements, and where it knowingly differs from ArduPlane, is in
docs/sitl.md ("The MAVLink endpoint"), with the ArduPlane
behaviour it copies. It is polled by the SITL
loop on sim time: `poll(now)` drains the socket, answers, and sends the
streams that are due. All message times (`time_boot_ms`, SYSTEM_TIME) are
sim time, so a companion plans against an accelerated SITL at sim speed.
"""
from .config import FIRMWARES, EndpointConfig, Stats, firmware_version
from .core import VehicleEndpoint
from .streams import adsb_altitude

__all__ = ["FIRMWARES", "EndpointConfig", "Stats", "VehicleEndpoint", "adsb_altitude", "firmware_version"]
