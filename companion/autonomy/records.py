"""Decisions and scenes as JSON records: what `decisions.jsonl` holds, enough
to replay every decision offline (`companion replay`) and to explain it."""
from __future__ import annotations

import hashlib
import json
import math

import numpy as np

from ..sorts import Decision, PrimitiveSet
from ..types import Agent, AircraftState, GuidedTargets, Scene
from .. import units


def state_record(s: AircraftState) -> list[float]:
    """Full precision (JSON keeps a float's repr): a replayed decision sees
    exactly the numbers the flight planned with."""
    return [s.t, s.east, s.north, s.alt, s.heading, s.airspeed, s.climb_rate, s.turn_rate]


def state_from_record(r) -> AircraftState:
    return AircraftState(*[float(x) for x in r])


def agent_record(a: Agent) -> dict:
    return {"id": a.id, "goal": a.goal, "airborne": a.airborne, "state": state_record(a.state),
            "history": np.asarray(a.history, dtype=float).tolist()}


def agent_from_record(r: dict) -> Agent:
    return Agent(str(r["id"]), state_from_record(r["state"]), str(r["goal"]),
                 np.asarray(r["history"], dtype=float).reshape(-1, 3), bool(r["airborne"]))


def scene_record(scene: Scene) -> dict:
    return {"time": scene.time, "wind_en": list(scene.wind_en),
            "agents": [agent_record(a) for a in scene.agents]}


def scene_from_record(r: dict) -> Scene:
    agents = [agent_from_record(a) for a in r["agents"]]
    return Scene(float(r["time"]), agents[0], tuple(agents[1:]), tuple(float(w) for w in r["wind_en"]))


def digest(record: dict) -> str:
    """A short fingerprint of a scene record (to find a decision, compare runs)."""
    return hashlib.sha1(json.dumps(record, sort_keys=True).encode()).hexdigest()[:12]


def targets_record(t: GuidedTargets | None) -> dict | None:
    if t is None:
        return None
    return {"airspeed_kt": round(units.mps_to_kt(t.airspeed), 1),
            "altitude_ft": round(units.m_to_ft(t.altitude), 0),
            "climb_rate_fpm": round(units.mps_to_fpm(t.climb_rate), 0),
            "heading_deg": round(units.heading_deg(t.heading), 1),
            "lateral_accel_mps2": round(t.lateral_accel, 2)}


def decision_record(d: Decision, scene: Scene, primitives: PrimitiveSet) -> dict:
    """A decision with its scene (full, for replay), the primitive, the
    search's root summary and the time it took."""
    sc = scene_record(scene)
    info = {k: v for k, v in d.info.items() if k != "fallback"}
    return {"type": "decision", "t": round(scene.time, 3), "action": int(d.action),
            "primitive": primitives.describe(d.action), "latency_ms": round(d.elapsed_s * 1000.0, 2),
            "simulations": d.simulations,
            "value": None if d.value is None or not math.isfinite(d.value) else round(d.value, 4),
            "fallback": d.info.get("fallback"), "info": info,
            "root": d.root.moves() if d.root is not None else None,
            "digest": digest(sc), "scene": sc}
