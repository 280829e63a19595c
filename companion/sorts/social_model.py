"""The learned social module: a small network over the agent and its
neighbours, with attention over the neighbours, giving a categorical
distribution over the primitives it will fly next (paper Eq. 1).

Weights files (.pt) carry the feature layout, the primitive set and the
airport they were trained for; a file made for anything else is refused.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

from ..airspace.airport import Airport
from ..types import Scene
from .features import FeatureLayout, encode, goal_index, primitive_signature
from .primitives import PrimitiveSet
from .social import SocialModelError

WEIGHTS_FORMAT = 1


class SocialNet(nn.Module):
    """Two heads on one encoding: logits over the primitives (p_s, what the
    planner uses) and the continuous 60-s future, 30 points every 2 s in the
    agent's frame, km (what ADE/FDE are measured on)."""

    def __init__(self, ego_dim: int, nbr_dim: int, actions: int, width: int = 128,
                 future_points: int = 30):
        super().__init__()
        self.ego = nn.Sequential(nn.Linear(ego_dim, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())
        self.nbr = nn.Sequential(nn.Linear(nbr_dim, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU())
        self.query = nn.Linear(width, 64)
        self.key = nn.Linear(64, 64)
        self.value = nn.Linear(64, 64)
        self.head = nn.Sequential(nn.Linear(width + 64, 256), nn.ReLU(), nn.Linear(256, actions))
        self.future_points = future_points
        self.track = nn.Sequential(nn.Linear(width + 64, 256), nn.ReLU(), nn.Linear(256, 3 * future_points))

    def encode(self, ego: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h = self.ego(ego)
        z = self.nbr(nbr)
        score = (self.query(h)[:, None, :] * self.key(z)).sum(-1) / 8.0
        score = score.masked_fill(~mask, -1e9)
        w = torch.softmax(score, dim=-1) * mask.any(-1, keepdim=True)   # nobody around: no context
        context = (w[..., None] * self.value(z)).sum(1)
        return torch.cat([h, context], dim=-1)

    def forward(self, ego: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Logits (B, A) from ego (B, E), neighbours (B, K, F), mask (B, K)."""
        return self.head(self.encode(ego, nbr, mask))

    def future(self, ego: torch.Tensor, nbr: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B, 30, 3) km in each agent's frame."""
        return self.track(self.encode(ego, nbr, mask)).view(-1, self.future_points, 3)


def save_weights(path: str | Path, net: SocialNet, layout: FeatureLayout,
                 primitives: PrimitiveSet, airport: Airport, meta: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": WEIGHTS_FORMAT, "layout": json.dumps(layout.to_dict()),
                "primitives": json.dumps(primitive_signature(primitives)),
                "airport": airport.icao, "width": net.head[0].in_features - 64,
                "meta": json.dumps(meta), "state_dict": net.state_dict()}, path)


def load_weights(path: str | Path, layout: FeatureLayout, primitives: PrimitiveSet,
                 airport: Airport) -> tuple[SocialNet, dict]:
    path = Path(path)
    how = ("train them with `companion train-social --data DIR --out PATH` "
           "(synthetic data: `sitl gen-data --hours H --seed S --out DIR`)")
    if not path.exists():
        raise SocialModelError(f"{path}: social-model weights not found; {how}")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        fmt = blob["format"]
        saved_layout = json.loads(blob["layout"])
        saved_prims = json.loads(blob["primitives"])
    except Exception as exc:   # pickle, zip and key errors: one clear message
        # (torch's own text, many lines about its pickle settings, would only mislead here)
        raise SocialModelError(f"{path}: not a readable social-model weights file (damaged, or not written "
                               f"by train-social: {type(exc).__name__}); {how}") from None
    if fmt != WEIGHTS_FORMAT:
        raise SocialModelError(f"{path}: weights format {fmt}, this version reads {WEIGHTS_FORMAT}")
    if saved_prims != primitive_signature(primitives):
        raise SocialModelError(f"{path}: made for another primitive set "
                               f"({saved_prims.get('size')} primitives of {saved_prims.get('duration_s')} s, "
                               f"{saved_prims.get('samples')} samples); retrain for this one: {how}")
    if saved_layout != layout.to_dict():
        diff = {k: (saved_layout.get(k), v) for k, v in layout.to_dict().items() if saved_layout.get(k) != v}
        raise SocialModelError(f"{path}: made for another feature layout (file vs now: {diff}); {how}")
    if blob["airport"] != airport.icao:
        raise SocialModelError(f"{path}: trained for {blob['airport']}, not {airport.icao}; {how}")
    net = SocialNet(layout.ego_dim, layout.nbr_dim, primitives.size, int(blob["width"]))
    try:
        net.load_state_dict(blob["state_dict"])
    except RuntimeError as exc:
        raise SocialModelError(f"{path}: weights do not fit the network ({exc})") from None
    net.eval()
    return net, json.loads(blob["meta"])


def agent_track(agent, history_s: int) -> np.ndarray:
    """The agent's last `history_s` s at 1 Hz (history_s + 1 samples), ending
    at its state; a short history is extended back along its velocity."""
    h = np.asarray(agent.history, dtype=float)
    if len(h) == 0 or not np.allclose(h[-1], agent.state.position):
        h = np.concatenate([h.reshape(-1, 3), agent.state.position[None]])
    n = history_s + 1
    if len(h) >= n:
        return h[-n:]
    v = h[-1] - h[-2] if len(h) >= 2 else agent.state.ground_velocity()
    back = h[0] - v * np.arange(n - len(h), 0, -1)[:, None]
    return np.concatenate([back, h])


class LearnedSocial:
    name = "learned"

    def __init__(self, path: str | Path, airport: Airport, primitives: PrimitiveSet):
        self.layout = FeatureLayout.for_airport(airport)
        self.net, self.meta = load_weights(path, self.layout, primitives, airport)
        self.airport = airport
        self.path = str(path)
        torch.set_num_threads(1)     # decisions run one thread; batches are tiny

    def action_distributions(self, scene: Scene, agents: Sequence[int],
                             tracks: np.ndarray | None = None) -> np.ndarray:
        everyone = scene.agents
        hist = np.stack([agent_track(a, self.layout.history_s) for a in everyone])
        goals = np.array([goal_index(self.layout, a.goal) for a in everyone])
        ego, nbr, mask = encode(self.layout, self.airport, hist, goals, scene.wind_en, list(agents))
        with torch.inference_mode():
            logits = self.net(torch.from_numpy(ego), torch.from_numpy(nbr), torch.from_numpy(mask))
            return torch.softmax(logits, dim=-1).numpy().astype(float)

