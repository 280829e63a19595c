"""Controllers that live inside the simulator process (see sitl.world.Controller).

Planner-flown aircraft run the companion's own PlannerPilot; these classes
only connect it (and the rule-based pattern pilots) to a world's aircraft.
"""
from __future__ import annotations

import math

from companion.airspace.airport import Runway
from companion.autonomy.approach import handover_item, landing_mission, short_final
from companion.autonomy.pilot import PlannerPilot
from companion.types import AircraftState, GuidedTargets


class PlannedFlight:
    """The kinematic world: the pilot's targets, every tick (no handover; the
    experiment ends the flight at the landing gate)."""
    finished = False              # the experiment ends it

    def __init__(self, pilot: PlannerPilot):
        self.pilot = pilot
        self.decisions = pilot.decisions
        self.events = pilot.events

    def update(self, t: float, own: AircraftState, view) -> GuidedTargets | None:
        return self.pilot.step(t, own, view.scene).targets


class MavlinkControlled:
    """Targets come over MAVLink; the world asks nothing of this controller.
    After an AUTO landing's stop it taxis clear (leaves the world) when the
    runway occupancy time is up, as in-process traffic does."""

    def __init__(self, vehicle=None, occupancy_s: float | None = None):
        self.vehicle = vehicle
        self.occupancy_s = occupancy_s
        self.stopped_at: float | None = None
        self.finished = False

    @property
    def landing(self) -> bool:
        """Handed over to the AUTO landing (by its companion)."""
        return self.vehicle is not None and self.vehicle.autopilot.mode == "AUTO"

    def update(self, t, own, view):
        v = self.vehicle
        if v is not None and self.occupancy_s is not None and v.landed:
            if self.stopped_at is None:
                self.stopped_at = t
            self.finished = t - self.stopped_at >= self.occupancy_s
        return None


class ArduPlaneControlled(MavlinkControlled):
    """Flown by the ArduPlane firmware (its companion commands it over the
    firmware's MAVLink); each tick its ADS-B receiver hears the other
    aircraft and passes what it heard to the firmware."""

    def update(self, t, own, view):
        self.vehicle.hear(t, view.world)
        return super().update(t, own, view)


class TrafficController:
    """An in-process pilot (pattern pilot or planner) flying a JSBSim aircraft
    in GUIDED. It hands over to the autopilot's AUTO landing on a short final
    (a planner's pilot decides that itself, a pattern pilot is checked here),
    and after the stop it taxis clear (leaves the world) when the runway
    occupancy time is up. A pattern pilot is asked every `period_s`."""

    def __init__(self, inner, vehicle, runway: Runway, period_s: float, occupancy_s: float):
        self.inner = inner
        self.vehicle = vehicle
        self.runway = runway
        self.period_s = period_s
        self.occupancy_s = occupancy_s
        self.next_t = 0.0
        self.landing = False
        self.finished = False
        self.stopped_at: float | None = None
        self.events = getattr(inner, "events", [])

    def hand_over(self) -> None:
        """Land now, from wherever it is (self-play: the landing gate was crossed)."""
        if not self.landing:
            v = self.vehicle
            v.autopilot.set_mission(landing_mission(v.airport, self.runway, v.params.approach),
                                    current=handover_item(self.runway, v.state))
            v.autopilot.set_mode("AUTO", v.sample)
            v.autopilot.airspeed_override = v.params.approach.approach_speed     # the fixes on the way
            self.landing = True

    def update(self, t: float, own: AircraftState, view) -> GuidedTargets | None:
        v = self.vehicle
        if self.landing and isinstance(self.inner, PlannerPilot) and not v.on_ground and v.crash is None:
            step = self.inner.step(t, own, view.scene, wind_en=view.wind_en)   # the watch over the final
            if step.go_around:
                v.autopilot.set_mode("GUIDED", v.sample)
                self.landing = False
                return step.targets
        if self.landing:
            if v.landed and self.stopped_at is None:
                self.stopped_at = t
            if self.stopped_at is not None and t - self.stopped_at >= self.occupancy_s:
                self.finished = True
            return None
        if v.crash is not None:
            return None
        if isinstance(self.inner, PlannerPilot):
            step = self.inner.step(t, own, view.scene)
            if step.hand_over:
                self.hand_over()
            return step.targets
        if short_final(self.runway, own, v.airport.field_elevation, v.params.approach):
            self.hand_over()
            self.events.append((t, "short final: AUTO landing"))
            return None
        if getattr(self.inner, "leg", None) == "rollout":
            # past the threshold without a handover: too high or not aligned
            self.inner.go_around(t, own, "not established for the landing")
        if t + 1e-9 < self.next_t:
            return None
        self.next_t = t + self.period_s
        return self.inner.update(t, own, view)


class RolloutController:
    """After touchdown: roll along the runway, slowing to taxi speed, on the
    ground, for the runway occupancy time; then the flight is over."""

    def __init__(self, runway: Runway, field_elevation: float, landed_at: float,
                 occupancy_s: float, taxi_speed: float = 8.0):
        self.runway = runway
        self.field_elevation = field_elevation
        self.landed_at = landed_at
        self.occupancy_s = occupancy_s
        self.taxi_speed = taxi_speed
        self.finished = False

    def update(self, t: float, own: AircraftState, view) -> GuidedTargets:
        elapsed = t - self.landed_at
        self.finished = elapsed >= self.occupancy_s
        frac = min(max(elapsed / max(self.occupancy_s, 1e-6), 0.0), 1.0)
        speed = max(own.airspeed * (1.0 - 0.15 * frac) if elapsed > 0 else own.airspeed,
                    self.taxi_speed)
        return GuidedTargets(speed, 5.0, self.field_elevation, self.runway.heading % (2 * math.pi),
                             3.0)
