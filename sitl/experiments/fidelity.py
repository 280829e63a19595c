"""`sitl primitive-fidelity`: how well the aircraft flies the planner's
primitives.

Each primitive is flown for its 20 s by the c172p through the guided
autopilot, exactly as in-process traffic flies it (the PrimitiveExecutor's
targets, asked once a second), from a trimmed, wings-level start, in a few
winds and from two start speeds: the primitive's own airspeed (steady) and
cruise (a speed change on top). The flown track is compared, second by
second, with the one the planner predicted from the same start state:

    end error     distance between the flown and the predicted positions at 20 s
    track error   the mean of that distance over the 20 one-second samples

and what the aircraft reached against what the primitive asked (climb rate,
airspeed at the end). A primitive the aircraft cannot fly is one whose climb
rate it reaches less than `CLIMB_REACHED` of, or whose airspeed it is more
than `SPEED_MISSED_KT` off at the end, in steady air from its own speed.
"""
from __future__ import annotations

import math
import multiprocessing as mp
from dataclasses import dataclass, replace

import numpy as np

from companion import units
from companion.airspace.airport import Airport
from companion.geo import wind_vector
from companion.sorts import PrimitiveExecutor, PrimitiveSet
from companion.types import AircraftState

from sitl.vehicle.aircraft_params import AircraftParams
from sitl.vehicle.jsbsim_vehicle import JSBSimVehicle

START_HEIGHT_FT = 3000            # above the field: room for 20 s at 1000 ft/min down
CLIMB_REACHED = 0.7               # the climb rate reached at least this fraction of the primitive's ...
SPEED_MISSED_KT = 5.0             # ... and the airspeed within this at the end, or it cannot be flown
WINDS = ((0.0, 0.0), (0.0, 10.0), (90.0, 10.0))    # (from, relative to the start heading deg; kt)


@dataclass(frozen=True)
class FidelityCase:
    action: int
    start_airspeed: float         # m/s (calibrated at the trim)
    wind_relative_deg: float
    wind_kt: float


def fly_case(vehicle: JSBSimVehicle, airport: Airport, prims: PrimitiveSet, lead_s: float,
             case: FidelityCase, heading: float = 0.0) -> dict:
    """Fly one primitive from a trimmed start; compare with its prediction."""
    wind = wind_vector(heading + math.radians(case.wind_relative_deg), units.kt_to_mps(case.wind_kt))
    alt0 = airport.field_elevation + units.ft_to_m(START_HEIGHT_FT)
    vehicle.start_air(AircraftState(0.0, 0.0, 0.0, alt0, heading, case.start_airspeed), wind)
    s0 = vehicle.state
    ex = PrimitiveExecutor(prims, lead_s)
    ex.start(case.action, s0)
    flown = [s0.position]
    climbs, speeds = [], []
    for k in range(int(round(prims.duration))):
        vehicle.set_targets(ex.targets(s0.t + k))
        vehicle.step(1.0, wind)
        s = vehicle.state
        flown.append(s.position)
        climbs.append(s.climb_rate)
        speeds.append(s.airspeed)              # true, as the primitive's
    return run_record(prims, case, s0, wind, np.array(flown), climbs, speeds, vehicle.crash is not None)


def run_record(prims: PrimitiveSet, case: FidelityCase, s0: AircraftState, wind, flown: np.ndarray,
               climbs: list, speeds: list, crashed: bool) -> dict:
    """One flown primitive as runs.jsonl keeps it, whoever flew it: its
    errors against the prediction from `s0`, the climb and the speed it
    reached, and what it takes to score it again without flying."""
    predicted = predict(prims, s0, wind, case.action, len(flown))
    commanded_climb = float(prims.climb_rate[case.action])
    reached_climb = float(np.max(climbs)) if commanded_climb > 0 else float(np.min(climbs))
    return {
        "action": case.action, "primitive": prims.describe(case.action),
        "family": int(prims.family[case.action]),
        "start_airspeed_kt": round(units.mps_to_kt(case.start_airspeed), 1),
        "wind_relative_deg": case.wind_relative_deg, "wind_kt": case.wind_kt,
        **track_errors(flown, predicted),
        "climb_fpm_commanded": round(units.mps_to_fpm(commanded_climb)),
        "climb_fpm_reached": round(units.mps_to_fpm(reached_climb)),
        "airspeed_kt_commanded": round(units.mps_to_kt(float(prims.airspeed[case.action])), 1),
        "airspeed_kt_end": round(units.mps_to_kt(speeds[-1]), 1),      # true airspeed, as the primitive's
        "crashed": crashed,
        # to compare other predictions (or fit a response) without flying again
        "start": [s0.t, s0.east, s0.north, s0.alt, s0.heading, s0.airspeed, s0.climb_rate, s0.turn_rate],
        "wind_en": [float(wind[0]), float(wind[1])],
        "flown": np.round(flown, 2).tolist(),
    }


def track_errors(flown: np.ndarray, predicted: np.ndarray) -> dict:
    """The end-point error (m: all, horizontal, vertical) and the mean
    track error of a flown track against its prediction, second by second."""
    d = flown - predicted
    dist = np.sqrt(np.sum(d ** 2, axis=1))
    return {"end_error_m": round(float(dist[-1]), 1),
            "end_error_horizontal_m": round(float(np.hypot(*d[-1, :2])), 1),
            "end_error_vertical_m": round(float(d[-1, 2]), 1),
            "track_error_m": round(float(dist[1:].mean()), 1)}


def rescore(results: list[dict], prims: PrimitiveSet) -> list[dict]:
    """The same flights against another prediction (another response):
    their errors computed again from the recorded start, wind and track."""
    return [{**r, **track_errors(*_flown_and_predicted(r, prims))} for r in results]


def _flown_and_predicted(r: dict, prims: PrimitiveSet) -> tuple[np.ndarray, np.ndarray]:
    """A recorded flight's track, and `prims`' prediction from its recorded start and wind."""
    flown = np.asarray(r["flown"])
    return flown, predict(prims, AircraftState(*r["start"]), tuple(r["wind_en"]), r["action"], len(flown))


def predict(prims: PrimitiveSet, s0: AircraftState, wind, action: int, samples: int) -> np.ndarray:
    """The planner's track of a primitive at the flown seconds (samples, 3)."""
    pos, _ = prims.rollout_state(s0, wind)
    t_pred = np.concatenate([[0.0], prims.times])
    return np.stack([np.interp(np.arange(samples), t_pred, pos[action, :, k]) for k in range(3)], axis=1)


def cannot_fly(r: dict) -> str | None:
    """Why the aircraft cannot fly this primitive (steady air, from its own speed), or None."""
    c = r["climb_fpm_commanded"]
    if c != 0 and abs(r["climb_fpm_reached"]) < CLIMB_REACHED * abs(c):
        return f"reached {r['climb_fpm_reached']} of {c} ft/min"
    if abs(r["airspeed_kt_end"] - r["airspeed_kt_commanded"]) > SPEED_MISSED_KT:
        return f"{r['airspeed_kt_end']} kt at the end, not {r['airspeed_kt_commanded']}"
    return None


def cases(prims: PrimitiveSet, cruise: float, actions=None) -> list[FidelityCase]:
    actions = range(prims.size) if actions is None else actions
    out = []
    for a in actions:
        for rel, kt in WINDS:
            for v0 in (float(prims.airspeed[a]), cruise):
                out.append(FidelityCase(int(a), v0, rel, kt))
    return out


_STATE: dict = {}


def _init(airport: Airport, params: AircraftParams, prims: PrimitiveSet, lead_s: float) -> None:
    _STATE.update(airport=airport, params=params, prims=prims, lead_s=lead_s)


def _work(case: FidelityCase) -> dict:
    """Each case on a model of its own: a JSBSim model re-trimmed after a
    flight trims to a slightly different state (and now and then not at
    all), which would make a run depend on the one before it."""
    s = _STATE
    vehicle = JSBSimVehicle("FID", s["params"], s["airport"], seed=1)
    try:
        return fly_case(vehicle, s["airport"], s["prims"], s["lead_s"], case)
    finally:
        vehicle.close()


def sweep(airport: Airport, params: AircraftParams, prims: PrimitiveSet, lead_s: float,
          case_list: list[FidelityCase], jobs: int = 1, progress=None) -> list[dict]:
    return run_cases(case_list, _work, jobs, _init, (airport, params, prims, lead_s), progress)


def run_cases(case_list: list, work, jobs: int, initializer, initargs: tuple, progress=None,
              chunksize: int = 4, finish=None) -> list[dict]:
    """Every case through `work`, in order: here (jobs <= 1, set up by
    `initializer(*initargs)` and ended by `finish()`) or in a pool of `jobs`
    forked workers each set up so; `progress()` after each."""
    out = []
    if jobs <= 1:
        initializer(*initargs)
        try:
            for c in case_list:
                out.append(work(c))
                if progress:
                    progress()
        finally:
            if finish:
                finish()
        return out
    with mp.get_context("fork").Pool(jobs, initializer=initializer, initargs=initargs) as pool:
        for r in pool.imap(work, case_list, chunksize=chunksize):
            out.append(r)
            if progress:
                progress()
    return out


def summarise(results: list[dict], prims: PrimitiveSet) -> dict:
    """Per turn family (airspeed and bank) and overall, over the primitives
    the set lets the planner fly: the median and 90th percentile end and
    track errors, steady air from the primitive's own speed apart from the
    rest; and the primitives the aircraft cannot fly (all of them). A run
    whose settle leg never reached steady flight (the firmware's) starts
    from somewhere else than the case says: counted, left out."""
    unsettled = sum(1 for r in results if not r.get("settled", True))
    everything = results = [r for r in results if r.get("settled", True)]
    results = [r for r in results if prims.flyable[r["action"]]]
    def stats(rows):
        e = np.array([r["end_error_m"] for r in rows])
        tr = np.array([r["track_error_m"] for r in rows])
        return {"runs": len(rows), "end_error_m_median": round(float(np.median(e)), 1),
                "end_error_m_p90": round(float(np.percentile(e, 90)), 1),
                "track_error_m_median": round(float(np.median(tr)), 1)}
    steady = [r for r in results if r["wind_kt"] == 0 and r["start_airspeed_kt"] == r["airspeed_kt_commanded"]]
    families = {}
    for f in sorted({r["family"] for r in results}):
        rows = [r for r in results if r["family"] == f]
        a = rows[0]["primitive"]
        families[f"{a['airspeed_kt']:.0f} kt, bank {a['bank_deg']:+.0f}"] = {
            "steady": stats([r for r in rows if r in steady]), "all": stats(rows)}
    steady_all = [r for r in everything if r["wind_kt"] == 0
                  and r["start_airspeed_kt"] == r["airspeed_kt_commanded"]]
    unflyable = sorted({(r["action"], why) for r in steady_all if (why := cannot_fly(r))})
    return {"overall": {"steady": stats(steady), "all": stats(results)}, "unsettled_runs": unsettled,
            "families": families,
            "cannot_fly": [{"action": a, "primitive": prims.describe(a), "why": w} for a, w in unflyable]}


def end_errors(results: list[dict], prims: PrimitiveSet) -> np.ndarray:
    """The 20-s end-point errors of the flown tracks against `prims`' predictions."""
    out = []
    for r in results:
        flown, pred = _flown_and_predicted(r, prims)
        out.append(float(np.linalg.norm(flown[-1] - pred[-1])))
    return np.array(out)


def fit_response(results: list[dict], prims: PrimitiveSet, performance, passes: int = 2) -> dict:
    """The time constants that best predict the flights (median end error),
    each fitted on the runs only it shapes: level turns from wings level at
    their own speed (bank), straight climbs and descents at their own speed
    (climb), every flight (speed); over the primitives
    in the envelope, in turn, `passes` times."""
    mask = performance.can_fly(prims.airspeed, prims.climb_rate, prims.bank)
    results = [r for r in results if mask[r["action"]] and r.get("settled", True)]
    own = [r for r in results if r["start_airspeed_kt"] == r["airspeed_kt_commanded"]]
    groups = {
        "bank_tau_s": ([r for r in own if r["climb_fpm_commanded"] == 0 and r["primitive"]["bank_deg"] != 0],
                       np.arange(0.0, 4.01, 0.25)),
        "climb_tau_s": ([r for r in own if r["primitive"]["bank_deg"] == 0 and r["climb_fpm_commanded"] != 0],
                        np.arange(0.0, 8.01, 0.5)),
        # speed: all of them. An autopilot's speed change need not be a first-order lag (ArduPlane's
        # TECS takes 5 kt in seconds, 30 kt in minutes): the one lag that predicts the flights best
        "speed_tau_s": (results,
                        np.arange(0.0, 120.01, 2.0)),
    }
    best = dict(bank_tau_s=performance.response.bank_tau_s, climb_tau_s=performance.response.climb_tau_s,
                speed_tau_s=performance.response.speed_tau_s)
    report = {}
    for _ in range(passes):
        for name, (rows, grid) in groups.items():
            if not rows:                    # no flights that shape it (a sweep of a few --actions)
                report[name] = {"value": best[name], "median_end_error_m": None, "runs": 0}
                continue
            scores = []
            for value in grid:
                resp = replace(performance.response, **{**best, name: float(value)})
                scores.append(float(np.median(end_errors(rows, replace(prims, response=resp)))))
            k = int(np.argmin(scores))
            best[name] = float(grid[k])
            report[name] = {"value": best[name], "median_end_error_m": round(scores[k], 1), "runs": len(rows)}
    return {"fit": best, "by_group": report}
