"""Lockstep between the sim and the companions it serves (docs/sitl.md, "Clock and
lockstep"): at every whole sim second each companion is sent that second
(SYSTEM_TIME) and the sim waits for its next HEARTBEAT; whatever it sent
before that heartbeat (its commands for the second) is handled before the
sim moves on. A companion silent too long is let go and the sim runs on
free for it (its aircraft flies on, as a real one would through a link
outage); when it is heard again it is waited for again. One that has gone
(its process ended) is let go for good."""
from __future__ import annotations

import logging
import time
from typing import Callable

log = logging.getLogger(__name__)
# sim seconds run on once every aircraft is done, so that the companions see the landing
# (stopped, disarmed) and end LANDED rather than LANDING
LINGER_S = 5.0


class Lockstep:
    def __init__(self, endpoints: dict, timeout_s: float = 10.0, connect_timeout_s: float = 30.0,
                 stopped: Callable[[], bool] = lambda: False, alive: Callable[[str], bool] = lambda name: True):
        self.endpoints = dict(endpoints)        # name -> VehicleEndpoint
        self.timeout_s = timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.stopped = stopped
        self.alive = alive                      # False once a companion's process has ended
        self.off: dict[str, int] = {}           # let go: name -> its heartbeats then
        self.released = {name: 0 for name in self.endpoints}
        self.rejoined = {name: 0 for name in self.endpoints}

    def active(self):
        return [(name, ep) for name, ep in self.endpoints.items() if name not in self.off]

    def release(self, name: str, why: str) -> None:
        if name not in self.off:
            self.off[name] = self.endpoints[name].companion_heartbeats
            self.released[name] += 1
            log.info("lockstep: %s %s; running it free", name, why)

    def _rejoin(self) -> None:
        """A companion let go that heartbeats again (the link came back, it
        caught up) is waited for again; one whose process ended is not."""
        for name, heartbeats in list(self.off.items()):
            if self.endpoints[name].companion_heartbeats > heartbeats and self.alive(name):
                del self.off[name]
                self.rejoined[name] += 1
                log.info("lockstep: %s heard again; waiting for it again", name)

    def wait_for_companions(self, now: float) -> None:
        """The first heartbeat of every companion (it may still be starting)."""
        deadline = time.monotonic() + self.connect_timeout_s
        waiting = self.active()
        while waiting and time.monotonic() < deadline and not self.stopped():
            for _, ep in waiting:
                ep.poll(now)
            waiting = [(n, ep) for n, ep in waiting if ep.companion_heartbeats == 0]
            time.sleep(0.002)
        for name, _ in waiting:
            self.release(name, f"sent no heartbeat within {self.connect_timeout_s:.0f} s")

    def start(self, now: float) -> None:
        """Second 0 as a second like the others, whenever each companion came
        up: every endpoint sends its whole state again (a companion that
        started late missed the first), then the sim waits for the answer
        to SYSTEM_TIME. Without it the first second a companion acts on
        depends on which process started faster."""
        self.wait_for_companions(now)
        for _, ep in self.active():
            ep.restart_streams()
            ep.poll(now)
        self.barrier(now)

    def barrier(self, now: float) -> bool:
        """Heartbeats already waiting are drained first, so none is banked for
        a later second. True if the sim waited."""
        waited = False
        for name in self.off:
            self.endpoints[name].poll(now)
        self._rejoin()
        deadline = time.monotonic() + self.timeout_s
        for name, ep in self.active():
            ep.poll(now)
            seen = ep.companion_heartbeats
            ep.sync_time()
            while ep.companion_heartbeats <= seen:
                if not self.alive(name):
                    self.release(name, "companion ended")
                    break
                if self.stopped():
                    break
                if time.monotonic() > deadline:
                    self.release(name, f"silent for {self.timeout_s:.0f} s")
                    break
                waited = True
                time.sleep(0.0002)
                for _, other in self.active():      # every companion keeps hearing its autopilot
                    other.poll(now)
        return waited
