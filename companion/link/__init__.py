"""MAVLink: protocol facts shared by the companion and the SITL's vehicle
endpoint, and (later) the companion's connection and traffic table."""
