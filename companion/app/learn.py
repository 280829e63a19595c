"""`companion learn`: a field's traffic, as the companion heard it over
ADS-B in its own flights, made into TrajAir-format data; the social model
fine-tuned on it and the cost map rebuilt with it; both judged on flights
held out of the training, and written only if the model is better there
than the one in use.

The recordings' traffic is what the local pilots fly (the ownship, flown by
the planner, is left out). The last quarter of the flights (at least one)
is held out; the rest train, a tenth of them (at least one) validating.
"""
from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path

import numpy as np

from ..airspace.airport import PatternRules, load_airport
from ..errors import UsageError
from ..sorts import CostMap, load_planner_params
from ..trajair import from_local_track, wind_components, write_trajair_file
from .flightlog import FlightLog
from .records import RecordsError

GAP_S = 5.0              # a traffic track silent longer than this is split (a new aircraft id)
MIN_TRACK_S = 45         # shorter tracks hold no sample (20 s of past and 20 s of future)
HOLDOUT = 0.25


def recorded_tracks(log: FlightLog) -> list[np.ndarray]:
    """The traffic of one flight log, each as (T, 4) rows (t, east, north,
    alt) at whole seconds, linear between reports, cut at silences."""
    out = []
    for tr in log.traffic.values():
        if len(tr) < 2:
            continue
        order = np.argsort(tr[:, 0], kind="stable")
        tr = tr[order]
        cuts = np.flatnonzero(np.diff(tr[:, 0]) > GAP_S) + 1
        for part in np.split(tr, cuts):
            if len(part) < 2 or part[-1, 0] - part[0, 0] < MIN_TRACK_S:
                continue
            t = np.arange(math.ceil(part[0, 0]), math.floor(part[-1, 0]) + 1.0)
            out.append(np.column_stack([t] + [np.interp(t, part[:, 0], part[:, k]) for k in (1, 2, 3)]))
    return out


def flight_wind(log: FlightLog) -> tuple[float, float]:
    """The wind the companion estimated when it started flying (its reference record)."""
    ref = log.of_type("reference")
    return tuple(ref[-1]["wind_en"]) if ref and "wind_en" in ref[-1] else (0.0, 0.0)


def write_dataset(logs: list[FlightLog], airport, out: Path) -> dict:
    """TrajAir files, one scene per flight: out/{train,test}/flight_NNN.txt."""
    frame = airport.trajair_frame
    n_test = max(1, int(round(len(logs) * HOLDOUT)))
    splits = ["train"] * (len(logs) - n_test) + ["test"] * n_test
    entries = []
    for k, (log, split) in enumerate(zip(logs, splits, strict=True)):
        hw, cw = wind_components(frame, flight_wind(log))
        rows = []
        tracks = recorded_tracks(log)
        t0 = min((tr[0, 0] for tr in tracks), default=0.0)
        for ident, tr in enumerate(tracks, start=1):
            km = from_local_track(frame, tr[:, 1:])
            for t, (x, y, z) in zip(tr[:, 0], km, strict=True):
                rows.append((int(t - t0) + 1, ident, x, y, z, hw, cw))
        write_trajair_file(out / split / f"flight_{k:03d}.txt", rows)
        entries.append({"log": str(log.folder), "split": split, "tracks": len(tracks),
                        "rows": len(rows)})
    manifest = {"format": f"TrajAir, 1 Hz, km in the {airport.icao} runway frame", "generator": "companion learn",
                "airport": airport.icao, "airport_file": str(Path(airport.source).resolve()), "flights": entries}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def learn(log_dirs: list[Path], airport_file: Path, out: Path, params_file: Path, rules_file: Path,
          epochs: int = 12, seed: int = 0) -> dict:
    from ..sorts import load_weights, save_weights
    from ..social_training.train import TrainConfig, evaluate, load_split_samples, train
    if len(log_dirs) < 3:
        raise UsageError(f"companion learn: {len(log_dirs)} flight log(s); it needs at least 3 (two to train on, "
                         "one held out to judge the result)")
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"--out {out}: not empty; give a new folder (nothing was changed)")
    airport = load_airport(airport_file)
    params = load_planner_params(params_file)
    logs = []
    for d in log_dirs:
        try:
            logs.append(FlightLog.read(d, airport))
        except RecordsError as exc:
            raise UsageError(f"{d}: {exc}") from None
    if not any(recorded_tracks(log) for log in logs):
        raise UsageError(f"the {len(logs)} flight logs hold no traffic track of {MIN_TRACK_S} s or more "
                         "(ADS-B in their flight.tlog)")
    data = out / "data"
    manifest = write_dataset(logs, airport, data)
    net, meta, layout = load_weights(params.social_weights, params.primitives, airport)
    samples = load_split_samples(data, airport, layout, params.primitives, ("train", "val", "test"))
    cv = params.social_cv
    before = evaluate(net, layout, airport, params.primitives, cv, samples["test"])
    t0 = time.perf_counter()
    tuned, report = train({"train": samples["train"], "val": samples["val"]}, layout, params.primitives,
                          TrainConfig(seed=seed, epochs=epochs, lr=3e-4, patience=3), init=net)
    after = evaluate(tuned, layout, airport, params.primitives, cv, samples["test"])
    better = after["learned"]["ade_20s_km"] < before["learned"]["ade_20s_km"]
    result = {"airport": airport.icao, "flights": len(logs), "train_samples": len(samples["train"]),
              "val_samples": len(samples["val"]), "test_samples": len(samples["test"]),
              "model_in_use": str(params.social_weights), "held_out": {"in_use": before["learned"],
                                                                     "learned": after["learned"],
                                                                     "constant_velocity": before["constant_velocity"]},
              "fine_tune_s": round(time.perf_counter() - t0, 1), "epochs": len(report["epochs"]),
              "better": better, "written": []}
    if better:
        weights = out / "social.npz"
        save_weights(weights, tuned, layout, params.primitives,
                     list(dict.fromkeys([*meta.get("airports", []), airport.icao])),
                     {**report, "fine_tuned_from": str(params.social_weights), "recordings": manifest["flights"]})
        rules = PatternRules.load(rules_file)
        cm = CostMap.build(airport, rules, params.costmap, trajair=[data / "train"])
        cm.save(out / "costmap.npz")
        planner = _planner_file(Path(params_file), weights.resolve(), out / "sorts.toml")
        (out / "social.md").write_text(_card(result, weights))
        result["written"] = [str(weights), str(out / "costmap.npz"), str(out / "social.md"), str(planner)]
    (out / "report.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _planner_file(params_file: Path, weights: Path, out: Path) -> Path:
    """The planner file in use, its [social] weights naming the new model beside it: a file
    to fly with (`--params`), in a folder that can be moved (weights is its only path)."""
    line = f'weights = "{weights.name}"    # fine-tuned by companion learn from {params_file}'
    lines, table, done = [], None, False
    for text in params_file.read_text().splitlines():
        head = re.match(r"\s*\[([^\]]+)\]", text)
        if head and table == "social" and not done:        # [social] without weights: add it
            lines.append(line)
            done = True
        table = head.group(1).strip() if head else table
        if table == "social" and re.match(r"\s*weights\s*=", text):
            text, done = line, True
        lines.append(text)
    if not done:
        lines += [line] if table == "social" else ["", "[social]", line]
    out.write_text(f"# {params_file.name}, written by companion learn\n" + "\n".join(lines) + "\n")
    assert load_planner_params(out).social_weights.resolve() == weights.resolve(), out
    return out


def _card(r: dict, weights: Path) -> str:
    h = r["held_out"]
    rows = "\n".join(f"| {k} | {h['learned'][k]} | {h['in_use'][k]} | {h['constant_velocity'][k]} |"
                     for k in ("ade_20s_km", "fde_20s_km", "ade_60s_km", "fde_60s_km", "top1", "top5"))
    return (f"# Model card: `{weights.name}`, the social model fine-tuned at {r['airport']}\n\n"
            f"Fine-tuned by `companion learn` from `{r['model_in_use']}` on the ADS-B traffic of {r['flights']} "
            f"of the companion's own flights ({r['train_samples']} training and {r['val_samples']} validation "
            f"samples, {r['epochs']} epochs); judged on {r['test_samples']} samples of flights held out.\n\n"
            f"| held out | fine-tuned | in use | constant velocity |\n|---|---|---|---|\n{rows}\n\n"
            "Fly it with `--params sorts.toml` (the planner file in use, its `[social] weights` pointed here) "
            "and `--costmap costmap.npz` (the airport's pattern geometry plus the recorded tracks).\n")

