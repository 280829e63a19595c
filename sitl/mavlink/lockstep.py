"""Lockstep between the sim and the companions it serves (README, "Clock and
lockstep"): at every whole sim second each companion is sent that second
(SYSTEM_TIME) and the sim waits for its next HEARTBEAT; whatever it sent
before that heartbeat (its commands for the second) is handled before the
sim moves on. A companion silent too long is let go and the sim runs on
free for it; one that has gone (its process ended) is let go at once."""
from __future__ import annotations

import logging
import time
from typing import Callable

log = logging.getLogger(__name__)


class Lockstep:
    def __init__(self, endpoints: dict, timeout_s: float = 10.0, connect_timeout_s: float = 30.0,
                 stopped: Callable[[], bool] = lambda: False, alive: Callable[[str], bool] = lambda name: True):
        self.endpoints = dict(endpoints)        # name -> VehicleEndpoint
        self.timeout_s = timeout_s
        self.connect_timeout_s = connect_timeout_s
        self.stopped = stopped
        self.alive = alive                      # False once a companion's process has ended
        self.off: set[str] = set()

    def active(self):
        return [(name, ep) for name, ep in self.endpoints.items() if name not in self.off]

    def release(self, name: str, why: str) -> None:
        if name not in self.off:
            self.off.add(name)
            log.info("lockstep: %s %s; running it free", name, why)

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
            log.warning("lockstep: no companion heartbeat for %s within %.0f s; running it free",
                        name, self.connect_timeout_s)
            self.off.add(name)

    def barrier(self, now: float) -> bool:
        """Heartbeats already waiting are drained first, so none is banked for
        a later second. True if the sim waited."""
        waited = False
        deadline = time.monotonic() + self.timeout_s
        for name, ep in self.active():
            ep.poll(now)
            seen = ep.companion_heartbeats
            ep.sync_time()
            while ep.companion_heartbeats <= seen:
                if not self.alive(name):
                    self.release(name, "companion ended")
                    break
                if time.monotonic() > deadline or self.stopped():
                    log.warning("lockstep: companion of %s silent for %.0f s; running it free",
                                name, self.timeout_s)
                    self.off.add(name)
                    break
                waited = True
                time.sleep(0.0002)
                for _, other in self.active():      # every companion keeps hearing its autopilot
                    other.poll(now)
        return waited
