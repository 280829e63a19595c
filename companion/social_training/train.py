"""Training and evaluating the social model on TrajAir-format data.

A data folder holds `train/`, `val/` and `test/` sub-folders of TrajAir
files (what `sitl gen-data` writes, and how TrajAir's processed releases
are laid out; without `val/`, a tenth of the training scenes is held out).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..airspace.airport import Airport, load_airport
from ..config import params_path
from ..kinematics import arc_offsets, body_to_local
from ..trajair import TrajAirError, load_scenes
from ..types import Agent, AircraftState, Scene
from ..sorts import (ConstantVelocityParams, ConstantVelocitySocial, FeatureLayout, PrimitiveSet, SocialNet,
                     air_heading, ego_to_local, mirror_rows, save_weights)
from .data import Samples, build_samples


@dataclass(frozen=True)
class TrainConfig:
    seed: int = 0
    epochs: int = 40
    patience: int = 4
    batch: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    width: int = 128
    stride_s: int = 2
    threads: int = 2
    track_weight: float = 5.0       # loss = primitive NLL + this x mean future error (km)


def data_airport(data: str | Path, default: Airport) -> Airport:
    """The airport a data folder was flown at: its manifest's (what gen-data
    writes), else `default` (real TrajAir: KBTP, or the --airport given)."""
    manifest = Path(data) / "manifest.json"
    if not manifest.is_file():
        return default
    try:
        m = json.loads(manifest.read_text())
    except (OSError, ValueError) as exc:
        raise TrajAirError(f"{manifest}: not a readable manifest ({exc})") from None
    icao, file = m.get("airport"), m.get("airport_file")
    if not file:
        return default
    for candidate in (Path(file), params_path("airports", f"{str(icao).lower()}.toml")):
        if candidate.is_file():
            airport = load_airport(candidate)
            if airport.icao == icao:
                return airport
    raise TrajAirError(f"{manifest}: flown at {icao} ({file}), and no airport file of {icao} is found: "
                       f"put it back, or give the folder without its manifest and --airport")


def split_folders(data: str | Path) -> dict[str, Path]:
    data = Path(data)
    if not data.is_dir():
        raise TrajAirError(f"{data}: not a directory (expected train/, val/, test/ of TrajAir files)")
    found = {s: data / s for s in ("train", "val", "test") if (data / s).is_dir()}
    if "train" not in found:
        raise TrajAirError(f"{data}: no train/ folder of TrajAir files")
    return found


def load_split_samples(data, airport: Airport, layout: FeatureLayout, prims: PrimitiveSet,
                       splits=("train", "val"), stride_s: int = 2, progress=None) -> dict[str, Samples]:
    folders = split_folders(data)
    scenes = {s: load_scenes(folders[s]) for s in splits if s in folders}
    if "val" in splits and "val" not in scenes:       # hold out a tenth of the training scenes
        train = scenes["train"]
        if len(train) < 2:
            raise TrajAirError(f"{folders['train']}: {len(train)} training scene(s) and no val/ folder: "
                               "a validation scene is held out of train/, so it needs at least 2 "
                               "(generate more hours, or add a val/ folder)")
        cut = max(1, len(train) // 10)
        scenes["val"], scenes["train"] = train[:cut], train[cut:]
    return {s: build_samples(sc, airport, layout, prims, stride_s, progress) for s, sc in scenes.items()}


def train(samples: dict[str, Samples], layout: FeatureLayout, prims: PrimitiveSet,
          cfg: TrainConfig, progress=None, init: SocialNet | None = None) -> tuple[SocialNet, dict]:
    """A network trained on the samples; with `init`, fine-tuned from a copy of that one."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    rng = np.random.default_rng(cfg.seed)
    width = cfg.width if init is None else init.head[0].in_features - 64
    net = SocialNet(layout.ego_dim, layout.nbr_dim, prims.size, width)
    if init is not None:
        net.load_state_dict(init.state_dict())
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    tr, va = samples["train"], samples["val"]
    mirror = _mirror(layout, prims)
    t_ego, t_nbr, t_mask = (torch.from_numpy(x) for x in (tr.ego, tr.nbr, tr.mask))
    t_tgt, t_fut = (torch.from_numpy(x) for x in canonical(tr, mirror))
    best, best_state, bad, history = math.inf, None, 0, []
    t0 = time.perf_counter()
    for epoch in range(cfg.epochs):
        net.train()
        order = torch.from_numpy(rng.permutation(len(tr)))
        total = 0.0
        for start in range(0, len(tr), cfg.batch):
            idx = order[start:start + cfg.batch]
            z = net.encode(t_ego[idx], t_nbr[idx], t_mask[idx])
            loss = -(t_tgt[idx] * torch.log_softmax(net.head(z), -1)).sum(-1).mean()
            loss = loss + cfg.track_weight * _track_loss(net.track(z).view(-1, net.future_points, 3),
                                                          t_fut[idx])
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
            opt.step()
            total += float(loss.detach()) * len(idx)
        val = evaluate_nll(net, va, cfg.track_weight, mirror)
        history.append({"epoch": epoch + 1, "train_nll": round(total / len(tr), 4), "val_nll": round(val, 4)})
        if progress:
            progress(history[-1])
        if val < best - 1e-4:
            best, bad = val, 0
            best_state = {k: v.clone() for k, v in net.state_dict().items()}
        else:
            bad += 1
            if bad >= cfg.patience:
                break
    net.load_state_dict(best_state)
    net.eval()
    return net, {"epochs": history, "best_val_nll": round(best, 4),
                 "train_samples": len(tr), "val_samples": len(va),
                 "train_s": round(time.perf_counter() - t0, 1)}


def _track_loss(pred: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """Mean distance (km) over the known future points."""
    known = ~torch.isnan(truth[..., 0])
    d = torch.linalg.norm(pred - torch.nan_to_num(truth), dim=-1)
    return (d * known).sum() / known.sum().clamp(min=1)


def _mirror(layout: FeatureLayout, prims: PrimitiveSet) -> np.ndarray | None:
    return prims.mirror if layout.airport_independent else None


def canonical(s: Samples, mirror: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """The samples' soft targets and future tracks as the network sees them:
    mirrored where the runway frame mirrors the agent (its lateral axis and
    its primitives' banks change sign)."""
    if mirror is None:
        return s.target, s.future_ego
    future = s.future_ego.copy()
    future[..., 1] *= s.side.astype(np.float32)[:, None]
    return mirror_rows(s.target, s.side, mirror), future


def evaluate_nll(net: SocialNet, s: Samples, track_weight: float = 0.0, mirror: np.ndarray | None = None) -> float:
    """Validation loss: the same as training's."""
    net.eval()
    target, future = canonical(s, mirror)
    with torch.inference_mode():
        z = net.encode(torch.from_numpy(s.ego), torch.from_numpy(s.nbr), torch.from_numpy(s.mask))
        nll = -(torch.from_numpy(target) * torch.log_softmax(net.head(z), -1)).sum(-1).mean()
        track = _track_loss(net.track(z).view(-1, net.future_points, 3), torch.from_numpy(future))
        return float(nll + track_weight * track)


def learned_probabilities(net: SocialNet, s: Samples, mirror: np.ndarray | None = None) -> np.ndarray:
    """(M, A) p_s of each sample's agent, in the real world (mirrored back)."""
    with torch.inference_mode():
        logits = net(torch.from_numpy(s.ego), torch.from_numpy(s.nbr), torch.from_numpy(s.mask))
        p = torch.softmax(logits, -1).numpy()
    return p if mirror is None else mirror_rows(p, s.side, mirror)


# -- evaluation -------------------------------------------------------------------
def _cv_track(history: np.ndarray, seconds: int) -> np.ndarray:
    """Constant velocity and turn rate from the last seconds of a 1-Hz track."""
    v = (history[-1] - history[-3]) / 2.0
    h_now = math.atan2(v[0], v[1])
    d = history[-5, :2] - history[-7, :2]
    turn = math.remainder(h_now - math.atan2(d[0], d[1]), 2 * math.pi) / 4.0 if np.hypot(*d) > 1e-3 else 0.0
    t = np.arange(1, seconds + 1, dtype=float)
    fwd, right = arc_offsets(np.hypot(v[0], v[1]), turn, t)
    de, dn = body_to_local(h_now, fwd, right)
    return np.stack([history[-1, 0] + de, history[-1, 1] + dn, history[-1, 2] + v[2] * t], axis=-1)


def evaluate(net: SocialNet, layout: FeatureLayout, airport: Airport, prims: PrimitiveSet,
             cv_params: ConstantVelocityParams, s: Samples) -> dict:
    """ADE/FDE (km, 3-D) at 20 s and 60 s and top-1/top-5 accuracy of the
    primitive flown, for the learned model and the constant-velocity
    baseline. Positions are compared every 2 s (t = 2 ... 20 or 60 s); 60-s
    figures use the samples whose track lasts 60 s more."""
    mirror = _mirror(layout, prims)
    probs = learned_probabilities(net, s, mirror)
    with torch.inference_mode():
        ego_future = net.future(torch.from_numpy(s.ego), torch.from_numpy(s.nbr),
                                torch.from_numpy(s.mask)).numpy()
    if mirror is not None:              # the lateral axis back to the agent's own
        ego_future[..., 1] *= s.side[:, None]
    cv = ConstantVelocitySocial(cv_params, prims)
    cv_probs = np.empty_like(probs)
    truth = s.future[:, 1:60:2]                                   # t = 2, 4, ..., 60 s
    pred_l = np.empty_like(truth)
    pred_c = np.empty_like(truth)
    mode_err = np.empty(len(s))
    for i in range(len(s)):
        h = s.history[i]
        v = (h[-1] - h[-3]) / 2.0
        d = h[-5, :2] - h[-7, :2]
        turn = math.remainder(math.atan2(v[0], v[1]) - math.atan2(d[0], d[1]), 2 * math.pi) / 4.0
        air = air_heading(h, s.wind[i])
        speed = max(float(np.linalg.norm(v[:2] - s.wind[i])), 1.0)
        st = AircraftState(0.0, *h[-1], air, math.hypot(speed, v[2]), float(v[2]), turn)
        cv_probs[i] = cv.action_distributions(Scene(0.0, Agent("x", st, layout.runways[0], h), (),
                                                    tuple(s.wind[i])), [0])[0]
        pred_l[i] = ego_to_local(h, ego_future[i])
        pred_c[i] = _cv_track(h, 60)[1::2]
        pos, _ = prims.rollout(h[-1, 0], h[-1, 1], h[-1, 2], air, s.wind[i])
        mode = pos[0, int(np.argmax(probs[i])), 2::2]             # the most likely primitive, every 2 s
        mode_err[i] = float(np.mean(np.linalg.norm(mode - truth[i, :10], axis=1)))
    out = {"samples": len(s)}
    for name, p in (("learned", probs), ("constant_velocity", cv_probs)):
        top5 = np.argsort(-p, axis=1)[:, :5]
        out[name] = {"top1": round(float(np.mean(top5[:, 0] == s.label)), 4),
                     "top5": round(float(np.mean((top5 == s.label[:, None]).any(1))), 4),
                     "nll": round(float(-np.mean(np.log(np.maximum(p[np.arange(len(s)), s.label], 1e-12)))), 4)}
    long = ~np.isnan(truth[:, -1, 0])
    for name, pred in (("learned", pred_l), ("constant_velocity", pred_c)):
        e = np.linalg.norm(pred - truth, axis=-1) / 1000.0
        out[name]["ade_20s_km"] = round(float(e[:, :10].mean()), 4)
        out[name]["fde_20s_km"] = round(float(e[:, 9].mean()), 4)
        out[name]["ade_60s_km"] = round(float(e[long].mean()), 4)
        out[name]["fde_60s_km"] = round(float(e[long, -1].mean()), 4)
    out["learned"]["most_likely_primitive_ade_20s_km"] = round(float(mode_err.mean() / 1000.0), 4)
    out["samples_60s"] = int(long.sum())
    out["ade_20s_improvement"] = round(1.0 - out["learned"]["ade_20s_km"] /
                                       out["constant_velocity"]["ade_20s_km"], 4)
    return out


def train_and_save(datasets: list[tuple[Path, Airport]], out: Path, prims: PrimitiveSet, cv_params,
                   cfg: TrainConfig, progress_samples=None, progress_epoch=None) -> dict:
    """Train on one or more data folders, each of its own airport (the
    runway-frame features make their samples one set), and save."""
    t0 = time.perf_counter()
    parts: dict[str, list[Samples]] = {"train": [], "val": []}
    for data, airport in datasets:
        got = load_split_samples(data, airport, FeatureLayout.for_airport(airport), prims, ("train", "val"),
                                 cfg.stride_s, progress_samples)
        for split in parts:
            parts[split].append(got[split])
    samples = {split: Samples.concat(p) for split, p in parts.items()}
    prep_s = time.perf_counter() - t0
    layout = FeatureLayout.for_airport(datasets[0][1])
    net, report = train(samples, layout, prims, cfg, progress_epoch)
    airports = list(dict.fromkeys(a.icao for _, a in datasets))
    report.update({"data": [str(d) for d, _ in datasets], "airports": airports, "samples_s": round(prep_s, 1),
                   "seed": cfg.seed, "config": cfg.__dict__, "parameters": sum(p.numel() for p in net.parameters())})
    save_weights(out, net, layout, prims, airports, report)
    return report
