"""The SITL's MAVLink side: the ArduPlane-like vehicle endpoint, the ADS-B
it forwards, lockstep with companions, and a relay that can cut the link."""
