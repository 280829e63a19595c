"""ArduPilot's own ArduPlane SITL firmware as the autopilot of a world aircraft.

The firmware runs its real controllers, modes and AUTO landing; our world
stays the physics (ArduPilot's JSON backend, in lockstep: the firmware sends
servo PWMs, the world steps that aircraft's JSBSim model with them and answers
with its state) and the traffic (heard by the aircraft's ADS-B receiver and
injected into the firmware as ADSB_VEHICLE, which it forwards to the
companion as from a real receiver). The companion talks to the firmware's own
MAVLink port.

  firmware   the binary: found, checked, started in a scratch folder, watched, stopped
  physics    the JSON link: servo frames in, the aircraft's state out
  gate       the companion's link through the sim clock (lockstep), byte for byte
  harness    the SITL's own link to the firmware: boot, home, arm, mode, ADS-B in
  vehicle    the world's aircraft: FDM + firmware + ground judge
"""
