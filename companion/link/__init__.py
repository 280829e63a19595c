"""MAVLink: the connection (shared with the SITL's vehicle endpoint), the
decoding of an autopilot's messages into domain types, the ADS-B traffic
table and the guided commander."""
