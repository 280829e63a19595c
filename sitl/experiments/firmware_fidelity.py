"""The primitives flown by the ArduPlane firmware, for `sitl primitive-fidelity
--autopilot arduplane`: each case as sitl.experiments.fidelity flies it (a
primitive for its 20 s, the prediction from the same start state), but the
targets go to the firmware the way the companion sends them (its own
Commander: 43000 as EAS, the climb as a moving altitude with rate 0, 43002
with the turn's lateral-acceleration limit), once a second.

A firmware cannot be teleported between cases (its EKF would glitch), so
each worker keeps one firmware and chains the cases: before each, a settle
leg at the case's start airspeed, level at the base altitude, on the start
heading, in the case's wind, until the aircraft is steady; the primitive is
then flown from wherever that leg ended.
"""
from __future__ import annotations

import logging
import math
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

from companion import units
from companion.airspace.airport import Airport
from companion.geo import bearing, wind_vector
from companion.link.commander import Commander
from companion.sorts import PrimitiveExecutor, PrimitiveSet
from companion.types import AircraftState, GuidedTargets

from sitl.arduplane.vehicle import ArduPlaneVehicle
from sitl.experiments.fidelity import START_HEIGHT_FT, FidelityCase, run_cases, run_record
from sitl.vehicle.aircraft_params import AircraftParams

log = logging.getLogger(__name__)
SETTLE_MIN_S = 15.0           # at least this long on the settle leg ...
SETTLE_MAX_S = 90.0           # ... and at most this
STEADY_SPEED_KT = 1.5         # steady: the airspeed within this of the target ...
STEADY_CLIMB = 0.5            # ... the climb rate below this (m/s) ...
STEADY_BANK_DEG = 3.0         # ... wings level within this ...
STEADY_ALT_M = 15.0           # ... and this near the base altitude


class FirmwareFlights:
    """One firmware flying case after case."""

    def __init__(self, airport: Airport, params: AircraftParams, prims: PrimitiveSet, lead_s: float, binary: Path,
                 out_dir: Path | None, name: str = "FID"):
        self.airport, self.params, self.prims, self.lead_s = airport, params, prims, lead_s
        self.binary, self.out_dir, self.name = binary, out_dir, name
        self.base_alt = airport.field_elevation + units.ft_to_m(START_HEIGHT_FT)
        self.vehicle: ArduPlaneVehicle | None = None
        self.restarts = 0

    def _start(self, heading: float, airspeed: float) -> None:
        self.close()
        p = self.params
        self.vehicle = ArduPlaneVehicle(self.name, p, self.airport, 1, settings=p.arduplane, binary=self.binary,
                                        companion_url=None, lockstep=False, out_dir=self.out_dir, watchdog_s=0.0)
        self.vehicle.start_air(AircraftState(0.0, 0.0, -8000.0, self.base_alt, heading, airspeed), (0.0, 0.0),
                               "GUIDED")
        h = self.vehicle.harness
        self.commander = Commander(h.conn.mav, self.vehicle._sysid, 1, time.monotonic)
        self.t = 0.0

    def close(self) -> None:
        if self.vehicle is not None:
            self.vehicle.close()
            self.vehicle = None

    def _second(self, targets: GuidedTargets, wind) -> None:
        """One vehicle second on `targets`, sent as the companion sends them."""
        v = self.vehicle
        self.commander.send_targets(targets, self.airport.field_elevation, v.state.alt, self.t)
        for _ in range(20):
            v.step(0.05, wind)
        self.t += 1.0

    def fly(self, case: FidelityCase) -> dict:
        if self.vehicle is None or self.vehicle.crash is not None:
            if self.vehicle is not None:
                self.restarts += 1
            self._start(0.0, case.start_airspeed)
        v, prims = self.vehicle, self.prims
        # each case on the heading back toward home: hours of cases stay near it (700 km north, the
        # airport's flat frame is 10 % off in scale and the cases' errors with it)
        st = v.state
        heading = (round(math.degrees(bearing(st.east, st.north, 0.0, 0.0))) % 360 if math.hypot(st.east, st.north) > 3000
                   else round(math.degrees(st.heading)) % 360)
        heading = math.radians(heading)
        v.fdm.refuel()                  # hours of cases on one firmware: the c172p's 200 lb last ~5 h
        wind = wind_vector(heading + math.radians(case.wind_relative_deg), units.kt_to_mps(case.wind_kt))
        # the settle leg: level, at the start airspeed (EAS), on the start heading
        settle = GuidedTargets(units.eas_to_tas(case.start_airspeed, self.base_alt), 0.0, self.base_alt, heading, 0.0)
        settled = False
        for k in range(int(SETTLE_MAX_S)):
            self._second(settle, wind)
            s, st = v.sample, v.state
            if k >= SETTLE_MIN_S and abs(units.mps_to_kt(s.cas - case.start_airspeed)) < STEADY_SPEED_KT \
                    and abs(s.climb) < STEADY_CLIMB and abs(math.degrees(s.roll)) < STEADY_BANK_DEG \
                    and abs(st.alt - self.base_alt) < STEADY_ALT_M:
                settled = True
                break
        self.commander.cancel()                     # the primitive's climb starts from where it is
        s0 = v.state
        ex = PrimitiveExecutor(prims, self.lead_s)
        ex.start(case.action, s0)
        flown, climbs, speeds = [s0.position], [], []
        for k in range(int(round(prims.duration))):
            self._second(ex.targets(s0.t + k), wind)
            s = v.state
            flown.append(s.position)
            climbs.append(s.climb_rate)
            speeds.append(s.airspeed)
            if v.crash is not None:
                break
        flown = np.array(flown)
        while len(flown) < int(round(prims.duration)) + 1:        # a crash: its last position held
            flown = np.vstack([flown, flown[-1]])
            climbs.append(0.0)
            speeds.append(0.0)
        return {**run_record(prims, case, s0, wind, flown, climbs, speeds, v.crash is not None),
                "autopilot": "arduplane", "settled": settled}


_STATE: dict = {}


def _init(airport, params, prims, lead_s, binary, out_dir) -> None:
    name = f"FID{mp.current_process().pid % 1000}"
    _STATE["flights"] = FirmwareFlights(airport, params, prims, lead_s, binary, out_dir, name)


def _work(case: FidelityCase) -> dict:
    return _STATE["flights"].fly(case)


def sweep(airport: Airport, params: AircraftParams, prims: PrimitiveSet, lead_s: float, case_list: list,
          binary: Path, jobs: int = 1, out_dir: Path | None = None, progress=None) -> list[dict]:
    """Every case flown by the firmware, `jobs` firmwares side by side (each
    its own chain: a case's result depends a little on the one before it)."""
    return run_cases(case_list, _work, jobs, _init, (airport, params, prims, lead_s, binary, out_dir), progress,
                     chunksize=8, finish=lambda: _STATE.pop("flights").close())