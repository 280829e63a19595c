"""The companion's loop: an explicit state machine over a link, a clock and
a pilot (the app's own: the SITL's traffic flies the pilot without it).

    CONNECTING -> WAITING -> FLYING -> LANDING -> LANDED
                     ^         |  ^       |
                     |         v  |       v
                     +------ STANDBY <----+        FAILSAFE (from any state)

* CONNECTING: no heartbeat from the autopilot yet.
* WAITING: connected; not engaged (engagement: when the vehicle enters
  GUIDED, or at start, when the companion asks for GUIDED itself).
* FLYING: engaged and in GUIDED: a decision at the end of every 20-s
  primitive (vehicle clock), its targets streamed once per vehicle second.
* LANDING: handed over to the autopilot's AUTO landing on a short final;
  a conflict on final makes the companion go around (ArduPlane's own ADS-B
  avoidance does nothing in the landing stage).
* LANDED: stopped on the runway.
* STANDBY: someone else changed the mode (a pilot), or the companion could
  not fly (commands kept being refused, a mode it asked for was not
  reached): it commands nothing and never takes GUIDED back; if it gave up
  while the vehicle was still in GUIDED it asks for LOITER, so the aircraft
  is not left on its last targets (ArduPlane keeps them for ever). It
  re-engages when the vehicle enters GUIDED again.
* FAILSAFE: the autopilot's heartbeat is lost (> 3 s), or its position or
  clock stopped: no commands; the link is reopened, the streams asked for
  again; when it is back the companion picks up from the vehicle's mode:
  still GUIDED (or AUTO), it carries on; held in LOITER while the link was
  down, it asks for GUIDED again (`after_link_loss = "resume"`) or stands
  by (a second failsafe before GUIDED is back is the same link loss); in
  any other mode someone else took over: it stands by.

The loop acts once per vehicle second (the tick) and then heartbeats, so a
lockstep SITL waits for it; without ticks it still heartbeats at 1 Hz of
wall time, once it has heard the autopilot (its first heartbeat then comes
after its stream requests, and a lockstep SITL's first second is the same
whichever process started first). Every change of state, failsafe and decision is emitted as a
record, and failsafes and hand-overs are told to the ground station as
STATUSTEXT (rate-limited).

Its rooms: states.py (the states, the configuration), link.py (what it needs
of the vehicle, as small Protocols), machine.py (the state machine and the
flying), failsafe.py (the link and clock failsafes), handover.py (the AUTO
landing handed over to, watched, gone around from), pickup.py (a killed
companion's flight picked up), status.py (STATUSTEXT and status records).
"""
from .link import Link
from .machine import CompanionLoop
from .states import LoopConfig, PreviousFlight, State

__all__ = ["CompanionLoop", "Link", "LoopConfig", "PreviousFlight", "State"]
