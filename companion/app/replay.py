"""`companion replay LOG_DIR`: every recorded decision planned again, offline,
from its recorded scene, with the files the flight flew with; how many
choose the same primitive (for an escape, the one the planner chose before
the guard replaced it). Event-triggered decisions replay like the others:
their scene is recorded.

The planner is deterministic, but it keeps state between decisions (each
aircraft's reference path and its progress along it): the decisions are
replayed in order, the reference path set where the flight set it and
restarted where it started a new pattern, and given its 360 for spacing
where the flight gave it one. A flight whose decisions were cut
by a wall-time budget may replay differently on another machine.
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..aircraft import DEFAULT_RESPONSE
from ..autonomy.pilot import NEW_CIRCUIT, NEW_PATTERN
from ..autonomy.records import scene_from_record, state_from_record
from ..autonomy.sequencing import ORBIT_DONE, ORBIT_EVENT, Sequencer
from .records import RecordsError, check_planning_header, read_records
from .run import Planning


def replay(folder: Path, limit: int | None = None) -> dict:
    records = read_records(folder)
    h = check_planning_header(folder, records[0])
    try:
        planning = Planning.from_files(h["airport"], h["pattern_rules"], h["planner_params"], h["aircraft"],
                                       h.get("costmap"), h["planner"], h.get("response", DEFAULT_RESPONSE))
        own = h["own_id"]
    except KeyError as exc:
        raise RecordsError(f"{folder}: the header has no {exc.args[0]!r}") from None
    airport, rules, params, ctx, planner = (planning.airport, planning.rules, planning.params, planning.ctx,
                                            planning.planner)
    out = {"decisions": 0, "matched": 0, "fallbacks": 0, "escapes": 0, "mismatches": []}
    sequencer, orbit_due, orbit_over, circuit_due = None, False, False, False
    for rec in records:
        kind = rec.get("type")
        if kind == "reference":
            sequencer = Sequencer(params.sequencing, ctx, own, airport.runway(rec["runway"]).pattern_side)
            ctx.set_rules(own, replace(rules, base_extension=float(rec.get("base_extension_m", 0.0))))
            ctx.set_reference_path(own, airport.pattern_path(rec["runway"], state_from_record(rec["start"]),
                                                             ctx.rules_of(own)))
        elif kind == "event" and rec.get("what") in (NEW_PATTERN, NEW_CIRCUIT):
            ctx.forget(own)
            if sequencer is not None:
                sequencer.new_arrival()
            circuit_due = rec["what"] == NEW_CIRCUIT     # the circuit from the next decision's state
        elif kind == "event" and str(rec.get("what", "")).startswith(ORBIT_EVENT):
            orbit_due = sequencer is not None      # flown from the scene of the decision that follows
        elif kind == "event" and rec.get("what") == ORBIT_DONE:
            orbit_over = sequencer is not None
        elif kind == "decision":
            scene = scene_from_record(rec["scene"])
            if circuit_due:                        # before the sequence, as the flight did
                ctx.rejoin_circuit(scene.ego)
                circuit_due = False
            if orbit_over:
                sequencer.end_orbit()
            if orbit_due:
                sequencer.fly_orbit(scene)
            orbit_due = orbit_over = False
            if rec.get("fallback"):
                out["fallbacks"] += 1
                ctx.reference_action(scene)        # as the flight did: it moves the progress on
                continue
            d = planner.decide(scene)
            out["decisions"] += 1
            info = rec.get("info") or {}
            if info.get("escape"):          # the guard's escape replaced the planner's choice
                out["escapes"] += 1
            if d.action == info.get("planned_action", rec["action"]):
                out["matched"] += 1
            else:
                out["mismatches"].append({"t": rec["t"], "recorded": rec["primitive"],
                                          "replayed": params.primitives.describe(d.action)})
            if limit is not None and out["decisions"] >= limit:
                break
    out["match_fraction"] = round(out["matched"] / out["decisions"], 4) if out["decisions"] else None
    return out
