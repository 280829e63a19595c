"""`sitl landings`: AUTO landings from a final approach in a set of winds.

For tuning and checking the autopilot's landing: each case starts trimmed on
the extended centreline on the glide slope, takes the landing mission traffic
uses (companion.autonomy.approach.landing_mission), switches to AUTO and flies to a stop
(or a crash). Winds are given
relative to the runway: the default set covers calm, headwinds, a tailwind,
pure and quartering crosswinds from both sides.
"""
from __future__ import annotations

import math

from companion import units
from companion.airspace.airport import Airport
from companion.autonomy.approach import handover_item, landing_mission
from companion.geo import wind_vector
from companion.types import AircraftState

from sitl.vehicle.aircraft_params import AircraftParams
from sitl.vehicle.jsbsim_fdm import Turbulence
from sitl.vehicle.jsbsim_vehicle import JSBSimVehicle

# (wind direction relative to the runway heading, deg from the right; speed, kt)
DEFAULT_WINDS = ((0, 0), (0, 10), (0, 15), (180, 5), (90, 10), (-90, 10), (45, 13), (-45, 13),
                 (30, 8), (-60, 8))


def fly_landing(airport: Airport, params: AircraftParams, runway: str, final_nm: float,
                relative_from_deg: float, speed_kt: float, turbulence: str = "none",
                seed: int = 1, timeout_s: float = 600.0) -> dict:
    rw = airport.runway(runway)
    wind_from = (rw.heading + math.radians(relative_from_deg)) % (2 * math.pi)
    wind = wind_vector(wind_from, units.kt_to_mps(speed_kt))
    e, n = rw.from_runway(-units.nm_to_m(final_nm), 0.0)
    aim = params.approach.aim_for(rw)
    alt = airport.field_elevation + (units.nm_to_m(final_nm) + aim) * math.tan(params.approach.glide_slope)
    v = JSBSimVehicle("LAND", params, airport, seed=seed,
                      turbulence=Turbulence.named(turbulence, units.kt_to_mps(speed_kt)))
    v.start_air(AircraftState(0.0, float(e), float(n), alt, rw.heading, params.approach.approach_speed + 5.0),
                wind_en=wind)
    v.autopilot.set_mission(landing_mission(airport, rw, params.approach), current=handover_item(rw, v.state))
    v.autopilot.set_mode("AUTO", v.sample)
    v.autopilot.airspeed_override = params.approach.approach_speed      # the fixes on the way, as a companion asks
    crossed_at = None                   # over the threshold: the runway is occupied from here
    while v.sample.t < timeout_s and not v.landed and v.crash is None:
        v.step(0.05, wind)
        if crossed_at is None and rw.to_runway(*v.state.position[:2])[0] >= 0.0:
            crossed_at = v.sample.t
    u, lateral = rw.to_runway(*v.state.position[:2])
    td = v.monitor.touchdowns[0] if v.monitor.touchdowns else None
    return {"wind_from_relative_deg": relative_from_deg, "wind_kt": speed_kt,
            "headwind_kt": round(units.mps_to_kt(rw.headwind(wind)), 1),
            "outcome": "crashed" if v.crash else ("stopped" if v.landed else "timeout"),
            "crash": v.crash.reason if v.crash else None,
            "touchdown_sink_fpm": round(units.mps_to_fpm(td.sink)) if td else None,
            "touchdown_cas_kt": round(units.mps_to_kt(td.cas), 1) if td else None,
            "touchdown_past_threshold_m": round(float(rw.to_runway(td.east, td.north)[0])) if td else None,
            "stop_past_threshold_m": round(float(u)) if v.landed else None,
            "stop_off_centreline_m": round(float(lateral), 1) if v.landed else None,
            "threshold_to_stop_s": (round(v.sample.t - crossed_at, 1)
                                    if v.landed and crossed_at is not None else None)}
