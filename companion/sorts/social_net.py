"""The learned social module's network, in torch, for training it and for
evaluating it (companion.social_training); flying reads the same weights
with numpy alone (companion.sorts.social_model.SocialForward)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..airspace.airport import Airport
from .features import FeatureLayout
from .primitives import PrimitiveSet
from .social import SocialModelError
from .social_weights import read_weights, write_weights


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
                 primitives: PrimitiveSet, airports: list[str], meta: dict) -> None:
    arrays = {k: v.detach().cpu().numpy() for k, v in net.state_dict().items()}
    write_weights(path, arrays, net.head[0].in_features - 64, layout, primitives, airports, meta)


def load_weights(path: str | Path, primitives: PrimitiveSet,
                 airport: Airport) -> tuple[SocialNet, dict, FeatureLayout]:
    """The network of a weights file that flies at `airport`, its meta and its layout there."""
    arrays, width, meta, layout = read_weights(path, primitives, airport)
    net = SocialNet(layout.ego_dim, layout.nbr_dim, primitives.size, width)
    try:
        net.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in arrays.items()})
    except RuntimeError as exc:
        raise SocialModelError(f"{path}: weights do not fit the network ({exc})") from None
    net.eval()
    return net, meta, layout
