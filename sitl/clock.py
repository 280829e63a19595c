"""Pacing the simulation against the wall clock.

realtime: sim time advances with wall time (pairing with people, hardware);
speedup X: X times faster; fast: as fast as the CPU allows. Lockstep (the
sim waits for each companion once per sim second, see sitl.simulation) is
independent of the pace and makes CI flights repeatable.
"""
from __future__ import annotations

import time
from dataclasses import dataclass


@dataclass(frozen=True)
class ClockConfig:
    speedup: float | None = 1.0      # None = as fast as possible
    lockstep: bool = False
    lockstep_timeout_s: float = 10.0        # wall s a silent companion is waited for
    connect_timeout_s: float = 30.0         # lockstep: wall s to wait for the first companion

    def describe(self) -> str:
        pace = "as fast as possible" if self.speedup is None else (
            "real time" if self.speedup == 1.0 else f"{self.speedup:g}x real time")
        return pace + (", lockstep" if self.lockstep else "")


class Pacer:
    def __init__(self, speedup: float | None):
        if speedup is not None and not speedup > 0:
            raise ValueError(f"speedup must be > 0, got {speedup!r}")
        self.speedup = speedup
        self.wall0 = time.monotonic()
        self.sim0 = 0.0

    def rebase(self, sim_t: float) -> None:
        """After a wait that was not the sim's fault (lockstep), pace from here."""
        self.wall0, self.sim0 = time.monotonic(), sim_t

    def wait(self, sim_t: float) -> None:
        if self.speedup is None:
            return
        ahead = self.wall0 + (sim_t - self.sim0) / self.speedup - time.monotonic()
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < -1.0:          # fell behind (a slow step): do not try to catch up in a burst
            self.rebase(sim_t)
