"""The learned social module: a small network over the agent and its
neighbours, with attention over the neighbours, giving a categorical
distribution over the primitives it will fly next (paper Eq. 1). Trained
in torch (social_net.py); flown here as a numpy forward pass over the same
weights, so a companion needs no torch to fly and starts a second sooner.

Weights files carry the feature layout and the primitive set they were
trained for (and, for the layout fixed to one airport, that airport); a
file made for anything else is refused (social_weights.py).
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..airspace.airport import Airport
from ..types import Scene
from .features import encode, goal_index, mirror_rows, pattern_sides
from .primitives import PrimitiveSet
from .social import SocialModelError
from .social_weights import read_weights


class SocialForward:
    """SocialNet's policy head (social_net.py) in numpy, float32 as trained:
    the ego and neighbour encoders, the attention over the neighbours, the
    head's logits."""

    def __init__(self, arrays: dict[str, np.ndarray], ego_dim: int, nbr_dim: int, actions: int,
                 path: str | Path = "weights"):
        try:
            self.ego = [(arrays[f"ego.{i}.weight"].T.copy(), arrays[f"ego.{i}.bias"]) for i in (0, 2)]
            self.nbr = [(arrays[f"nbr.{i}.weight"].T.copy(), arrays[f"nbr.{i}.bias"]) for i in (0, 2)]
            self.query, self.key, self.value = ((arrays[f"{n}.weight"].T.copy(), arrays[f"{n}.bias"])
                                                for n in ("query", "key", "value"))
            self.head = [(arrays[f"head.{i}.weight"].T.copy(), arrays[f"head.{i}.bias"]) for i in (0, 2)]
        except KeyError as exc:
            raise SocialModelError(f"{path}: weights do not fit the network (no {exc.args[0]})") from None
        # the layers chain, from the features in to one logit per primitive out
        ins = [self.ego[0][0].shape[0], self.nbr[0][0].shape[0], self.head[1][0].shape[1]]
        if ins != [ego_dim, nbr_dim, actions] or self.head[0][0].shape[0] != self.ego[1][0].shape[1] + \
                self.value[0].shape[1]:
            raise SocialModelError(f"{path}: weights do not fit the network (inputs, outputs {ins}, "
                                   f"expected {[ego_dim, nbr_dim, actions]})")

    def logits(self, ego: np.ndarray, nbr: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(B, A) from ego (B, E), neighbours (B, K, F), mask (B, K)."""
        h = _mlp(ego, self.ego)
        z = _mlp(nbr, self.nbr)
        q = h @ self.query[0] + self.query[1]
        k = z @ self.key[0] + self.key[1]
        score = np.where(mask, (q[:, None, :] * k).sum(-1) / np.float32(8.0), np.float32(-1e9))
        w = _softmax(score) * mask.any(-1, keepdims=True)       # nobody around: no context
        context = (w[..., None] * (z @ self.value[0] + self.value[1])).sum(1)
        x = np.concatenate([h, context], axis=-1)
        (w0, b0), (w1, b1) = self.head
        return np.maximum(x @ w0 + b0, 0) @ w1 + b1

    def probabilities(self, ego: np.ndarray, nbr: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """(B, A) p_s: the softmax of the logits."""
        return _softmax(self.logits(ego, nbr, mask))


def _mlp(x: np.ndarray, layers) -> np.ndarray:
    for w, b in layers:                  # Linear then ReLU, each layer
        x = np.maximum(x @ w + b, 0)
    return x


def _softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def agent_track(agent, history_s: int) -> np.ndarray:
    """The agent's last `history_s` s at 1 Hz (history_s + 1 samples), ending
    at its state; a short history is extended back along its velocity."""
    h = np.asarray(agent.history, dtype=float)
    p = agent.state.position
    # np.allclose's test, written out: allclose costs more than the rest of this function
    if len(h) == 0 or not np.all(np.abs(h[-1] - p) <= 1e-8 + 1e-5 * np.abs(p)):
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
        arrays, _, self.meta, self.layout = read_weights(path, primitives, airport)
        self.net = SocialForward(arrays, self.layout.ego_dim, self.layout.nbr_dim, primitives.size, path)
        self.mirror = primitives.mirror if self.layout.airport_independent else None
        self.airport = airport
        self.path = str(path)

    def action_distributions(self, scene: Scene, agents: Sequence[int],
                             tracks: np.ndarray | None = None) -> np.ndarray:
        everyone = scene.agents
        hist = np.stack([agent_track(a, self.layout.history_s) for a in everyone])
        goals = np.array([goal_index(self.layout, a.goal) for a in everyone])
        ego, nbr, mask = encode(self.layout, self.airport, hist, goals, scene.wind_en, list(agents))
        p = self.net.probabilities(ego, nbr, mask).astype(float)
        if self.mirror is None:
            return p
        # the runway frame saw right-hand patterns mirrored: its primitives are their mirror images
        return mirror_rows(p, pattern_sides(self.layout, self.airport, goals[list(agents)]), self.mirror)

