"""The companion app: its configuration, the flight it runs over a MAVLink
link (`companion run`), the demo against the SITL, and the flight's records
(decision log, plot, replay)."""
