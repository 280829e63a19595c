"""A simulated aircraft: the JSBSim flight model (or the kinematic one), the
guided autopilot that flies it in ArduPlane's modes, and the ground contact
that judges its landings."""
