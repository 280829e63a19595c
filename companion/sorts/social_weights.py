"""The learned social module's weights file: the network's arrays with what
they were made for (the feature layout, the primitive set; for a layout
fixed to one airport, that airport), a file made for anything else refused
with the reason. Written as .npz (read
with numpy alone, so flying needs no torch); the .pt files of earlier
versions are still read, with torch, when it is installed."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..airspace.airport import Airport
from .features import FIXED_AIRPORT, RUNWAY_FRAME, FeatureLayout, primitive_signature
from .primitives import PrimitiveSet
from .social import SocialModelError

WEIGHTS_FORMAT = 1
HOW = ("train them with `companion train-social --data DIR --out PATH` "
       "(synthetic data: `sitl gen-data --hours H --seed S --out DIR`)")


def write_weights(path: str | Path, arrays: dict[str, np.ndarray], width: int, layout: FeatureLayout,
                  primitives: PrimitiveSet, airports: list[str], meta: dict) -> None:
    """The network's arrays (name -> float32) and what they were made for;
    `airports`: the ones its data came from."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    head = {"format": WEIGHTS_FORMAT, "layout": layout.to_dict(), "primitives": primitive_signature(primitives),
            "trained_at": list(airports), "width": int(width), "meta": meta}
    if not layout.airport_independent:
        head["airport"] = airports[0]
    with path.open("wb") as fh:
        np.savez(fh, __head__=np.array(json.dumps(head)),
                 **{f"w:{k}": np.asarray(v, dtype=np.float32) for k, v in arrays.items()})


def read_weights(path: str | Path, primitives: PrimitiveSet,
                 airport: Airport) -> tuple[dict[str, np.ndarray], int, dict, FeatureLayout]:
    """(arrays, width, meta, layout) of a weights file made for this primitive
    set and a layout that can fly at `airport` (any airport for the runway
    frame; that one for a layout fixed to it)."""
    path = Path(path)
    if not path.exists():
        raise SocialModelError(f"{path}: social-model weights not found; {HOW}")
    try:
        head, arrays = _read_pt(path) if path.suffix == ".pt" else _read_npz(path)
        fmt, saved_layout, saved_prims = head["format"], dict(head["layout"]), head["primitives"]
        version = int(saved_layout["version"])
    except SocialModelError:
        raise
    except Exception as exc:   # zip, pickle, json and key errors: one clear message
        # (torch's own text, many lines about its pickle settings, would only mislead here)
        raise SocialModelError(f"{path}: not a readable social-model weights file (damaged, or not written "
                               f"by train-social: {type(exc).__name__}); {HOW}") from None
    if fmt != WEIGHTS_FORMAT:
        raise SocialModelError(f"{path}: weights format {fmt}, this version reads {WEIGHTS_FORMAT}")
    if version not in (FIXED_AIRPORT, RUNWAY_FRAME):
        raise SocialModelError(f"{path}: feature layout version {version}, this version reads "
                               f"{FIXED_AIRPORT} and {RUNWAY_FRAME}; {HOW}")
    if saved_prims != primitive_signature(primitives):
        raise SocialModelError(f"{path}: made for another primitive set "
                               f"({saved_prims.get('size')} primitives of {saved_prims.get('duration_s')} s, "
                               f"{saved_prims.get('samples')} samples); retrain for this one: {HOW}")
    here = FeatureLayout.for_airport(airport, version)
    if version == RUNWAY_FRAME:
        primitives.mirror         # noqa: B018  (refused now if the set cannot be mirrored)
    elif head.get("airport") != airport.icao:
        raise SocialModelError(f"{path}: trained for {head.get('airport')}, not {airport.icao} (its features "
                               f"name that airport's runways; a runway-frame model flies anywhere); {HOW}")
    if saved_layout != here.to_dict():
        diff = {k: (saved_layout.get(k), v) for k, v in here.to_dict().items() if saved_layout.get(k) != v}
        raise SocialModelError(f"{path}: made for another feature layout (file vs now: {diff}); {HOW}")
    return arrays, int(head["width"]), head["meta"], here


def _read_npz(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    with np.load(path, allow_pickle=False) as z:
        head = json.loads(str(z["__head__"]))
        arrays = {k[2:]: z[k] for k in z.files if k.startswith("w:")}
    return head, arrays


def _read_pt(path: Path) -> tuple[dict, dict[str, np.ndarray]]:
    try:
        import torch
    except ImportError:
        raise SocialModelError(f"{path}: a .pt weights file (of an earlier version) needs torch to read: "
                               f"install torch, or train the model again (train-social writes .npz)") from None
    blob = torch.load(path, map_location="cpu", weights_only=True)
    head = {"format": blob["format"], "layout": json.loads(blob["layout"]),
            "primitives": json.loads(blob["primitives"]), "airport": blob["airport"], "trained_at": [blob["airport"]],
            "width": blob["width"], "meta": json.loads(blob["meta"])}
    return head, {k: v.numpy() for k, v in blob["state_dict"].items()}
