"""A vehicle whose state is its flight model's latest sample (JSBSim, alone
or under ArduPlane's firmware), put into the airport's local frame once per
sample, when first asked for."""
from __future__ import annotations

from companion.airspace.airport import Airport
from companion.types import AircraftState
from companion.units import wrap_2pi

from sitl.vehicle.jsbsim_fdm import FdmSample


class SampledState:
    airport: Airport
    _sample: FdmSample
    _state: AircraftState | None          # set to None by each new sample

    @property
    def sample(self) -> FdmSample:
        return self._sample

    @property
    def state(self) -> AircraftState:
        """The exact local-frame state (the FDM's heading and true airspeed)."""
        if self._state is None:
            s = self._sample
            e, n, alt = self.airport.frame.to_local(s.lat, s.lon, s.alt)
            self._state = AircraftState(s.t, float(e), float(n), float(alt), float(wrap_2pi(s.yaw)),
                                        max(s.tas, 0.0), s.climb, s.yaw_rate)
        return self._state
