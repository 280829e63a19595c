"""What an aircraft's autonomy does, one implementation for the app and the
SITL's in-process traffic: the pilot (decision schedule, primitive execution),
the guard, the approach and handover, sequencing, the separation monitor."""
