"""Running a world with what surrounds it, the one way `sitl run`, self-play
and data generation all step theirs: every MAVLink endpoint polled before a
step (its companion's commands in), the world stepped, and at each whole
sim second the companions waited for (lockstep) and the pace kept against
the wall clock. What a run records each second is its own."""
from __future__ import annotations

from typing import Mapping

from sitl.clock import Pacer
from sitl.mavlink.lockstep import Lockstep
from sitl.world import World


class WorldRunner:
    def __init__(self, world: World, endpoints: Mapping[str, object] = (), lockstep: Lockstep | None = None,
                 pacer: Pacer | None = None):
        self.world = world
        self.endpoints = dict(endpoints)          # name -> VehicleEndpoint (sitl.mavlink.endpoint)
        self.lockstep = lockstep                  # None: nobody is waited for
        self.pacer = pacer                        # None: as fast as the CPU allows
        self._next_second = float(int(world.time)) + 1.0

    def poll(self) -> None:
        for ep in self.endpoints.values():
            ep.poll(self.world.time)

    def step(self) -> bool:
        """The endpoints polled, one world step; True when it reaches a whole
        sim second (each second once, whatever the step)."""
        self.poll()
        self.world.step()
        if self.world.time >= self._next_second - 1e-9:
            self._next_second += 1.0
            return True
        return False

    def barrier(self) -> None:
        """At a whole second: the companions waited for; a wait is not the
        sim's fault, so the pace starts again from here."""
        if self.lockstep is not None and self.lockstep.barrier(self.world.time) and self.pacer is not None:
            self.pacer.rebase(self.world.time)

    def tick(self) -> bool:
        """A step and, at a whole second, the barrier; True at a whole second."""
        whole = self.step()
        if whole:
            self.barrier()
        return whole

    def pace(self) -> None:
        if self.pacer is not None:
            self.pacer.wait(self.world.time)

    def linger(self, seconds: float) -> None:
        """Run on (every aircraft down) so the companions see the stop and the
        disarm and end LANDED rather than LANDING."""
        until = self.world.time + seconds
        while self.world.time < until - 1e-9:
            self.tick()
            self.pace()
