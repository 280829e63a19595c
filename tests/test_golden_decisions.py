"""Golden decisions: scenes of a recorded flight, each with the search's root
summary as the planner produced it when the file was written (visits, Q,
both priors, the moves left unpruned, the move chosen). Re-planned with the
shipped files and a fresh context, they must come out the same: a change
to the search's shape that changes a decision shows here first.

The files (tests/data/decisions/*.json) are written from a flight's log folder:
    python tests/test_golden_decisions.py LOG_DIR T [T ...]
(T: the decision's vehicle time; a decision after a new pattern starts its
reference path where the ego is), or their scenes re-planned as they stand:
    python tests/test_golden_decisions.py --replan
Write them again only for a change that is meant to change decisions (a new
social model, say), and say so in its commit.
"""
from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from companion.aircraft import DEFAULT_RESPONSE, ApproachProfile, Performance
from companion.airspace.airport import PatternRules, load_airport
from companion.autonomy.records import scene_from_record, state_from_record
from companion.sorts import load_planner_params, PlanningContext
from companion.sorts import CostMap
from companion.sorts import make_planner

GOLDEN = Path(__file__).parent / "data" / "decisions"
OWN = "OWN"


def plan(golden: dict, costmap: CostMap):
    """The decision a fresh planner makes on the golden scene."""
    airport, rules = load_airport(), PatternRules.load()
    params = load_planner_params().for_aircraft(Performance.load(response=DEFAULT_RESPONSE), ApproachProfile.load())
    ctx = PlanningContext(params, airport, rules, costmap)
    scene = scene_from_record(golden["scene"])
    ref = golden["reference"]
    ctx.set_rules(scene.ego.id, replace(rules, base_extension=ref["base_extension_m"]))
    ctx.set_reference_path(scene.ego.id, airport.pattern_path(ref["runway"], state_from_record(ref["start"]),
                                                              ctx.rules_of(scene.ego.id)))
    return make_planner("sorts", ctx).decide(scene)


def summary_record(d) -> dict:
    r = d.root
    return {"action": int(d.action), "simulations": int(d.simulations), "partner": d.info.get("partner"),
            "visits": r.visits.tolist(), "value": r.value.tolist(), "p_s": r.p_s.tolist(), "p_r": r.p_r.tolist(),
            "valid": r.valid.tolist()}


def golden_files() -> list[Path]:
    return sorted(GOLDEN.glob("*.json"))


def test_there_are_golden_decisions_of_different_scenes():
    files = golden_files()
    assert 4 <= len(files) <= 8, files
    scenes = [json.loads(p.read_text())["scene"] for p in files]
    assert len({len(s["agents"]) for s in scenes}) >= 2, "alone and with traffic"


@pytest.mark.parametrize("path", golden_files(), ids=lambda p: p.stem)
def test_a_golden_scene_plans_as_it_did(path, costmap):
    golden = json.loads(path.read_text())
    want, got = golden["expected"], summary_record(plan(golden, costmap))
    assert got["partner"] == want["partner"]
    assert got["valid"] == want["valid"], "the moves left unpruned"
    np.testing.assert_allclose(got["p_s"], want["p_s"], rtol=1e-5, atol=1e-8, err_msg="the social prior")
    np.testing.assert_allclose(got["p_r"], want["p_r"], rtol=1e-5, atol=1e-8, err_msg="the reference prior")
    assert got["simulations"] == want["simulations"]
    assert got["visits"] == want["visits"], "the search visited other moves"
    np.testing.assert_allclose(got["value"], want["value"], rtol=1e-5, atol=1e-8, err_msg="the backed-up values")
    assert got["action"] == want["action"], golden["about"]


def _write(log_dir: Path, times: list[float]) -> None:
    """The golden files of the decisions at `times` in a flight's log."""
    records = [json.loads(line) for line in (log_dir / "decisions.jsonl").read_text().splitlines()]
    header = records[0]
    for name in ("airport", "pattern_rules", "planner_params", "aircraft"):
        if Path(header[name]).name not in ("kbtp.toml", "pattern.toml", "sorts.toml", "c172p.toml"):
            raise SystemExit(f"the flight flew with {header[name]}: golden decisions use the shipped files")
    rules = PatternRules.load()
    costmap = CostMap.build(load_airport(), rules, load_planner_params().costmap)
    reference, new_pattern = None, False
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for rec in records:
        if rec["type"] == "reference":
            reference, new_pattern = rec, False
        elif rec["type"] == "event" and str(rec.get("what", "")).startswith("new "):
            new_pattern = True
        elif rec["type"] == "decision" and any(abs(rec["t"] - t) < 1e-6 for t in times):
            ego = rec["scene"]["agents"][0]
            ref = {"runway": reference["runway"], "base_extension_m": reference.get("base_extension_m", 0.0),
                   "start": ego["state"] if new_pattern else reference["start"]}
            golden = {"about": f"t = {rec['t']:g} s of a flight, {len(rec['scene']['agents'])} aircraft, "
                               f"partner {rec['info'].get('partner')}; flown: {rec['primitive']}",
                      "reference": ref, "scene": rec["scene"]}
            golden["expected"] = summary_record(plan(golden, costmap))
            out = GOLDEN / f"t{int(round(rec['t'])):04d}.json"
            out.write_text(json.dumps(golden, indent=1) + "\n")
            print(f"{out}: action {golden['expected']['action']} (flown {rec['action']})")


def _replan() -> None:
    """Each golden file's expected decision, planned again on its own scene."""
    costmap = CostMap.build(load_airport(), PatternRules.load(), load_planner_params().costmap)
    for path in golden_files():
        golden = json.loads(path.read_text())
        before = golden["expected"]["action"]
        golden["expected"] = summary_record(plan(golden, costmap))
        path.write_text(json.dumps(golden, indent=1) + "\n")
        print(f"{path}: action {golden['expected']['action']} (was {before})")


if __name__ == "__main__":
    if sys.argv[1:] == ["--replan"]:
        _replan()
    elif len(sys.argv) < 3:
        raise SystemExit(__doc__)
    else:
        _write(Path(sys.argv[1]), [float(t) for t in sys.argv[2:]])
