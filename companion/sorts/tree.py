"""The search tree's records: a node of the joint game, the partner's moves
rolled out once at an ego node, and the ego's move awaiting the partner's
reply. A tree level is one 20-s step of the joint state: the ego picks at
an ego node, the partner at the partner node below it (companion.sorts.mcts)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..types import AircraftState

EGO, PARTNER = 0, 1      # who moves at a node; also the index into a node's per-player tuples


@dataclass(frozen=True)
class PartnerMoves:
    """The partner's primitives from its state at an ego node, with its
    social and reference priors: shared by every partner node below."""
    pos: np.ndarray          # (A, T+1, 3) tracks
    hdg: np.ndarray          # (A, T+1) headings
    p_s: np.ndarray          # (A,) social prior
    p_r: np.ndarray          # (A,) reference prior


@dataclass(frozen=True)
class PendingMove:
    """At a partner node: the ego's move, chosen above, flown together with
    the partner's reply over the same 20 s."""
    action: int
    track: np.ndarray        # (T+1, 3)
    heading: np.ndarray      # (T+1,)


@dataclass(slots=True, eq=False)
class Node:
    # what the node is
    depth: int
    mover: int                                   # EGO or PARTNER
    states: tuple[AircraftState, AircraftState | None]   # (ego, partner) at the node's time
    tracks: tuple                                # each player's last track (T+1, 3), or its history at the root
    headings: tuple                              # the matching headings (T+1,), None for a history
    partner_active: bool                         # the partner is still in the game (not landed, present)
    pending: PendingMove | None = None           # partner nodes only
    terminal: float | None = None                # a known value: +1 landed, -1 no safe move, or the leaf at max depth
    partner_moves: PartnerMoves | None = None    # the partner's options at this state (ego nodes, and passed down)
    progress: tuple | None = None                # (ego, partner) index along their reference paths
    busy: tuple[float, ...] = ()                 # when the partner crossed the ego's strip's threshold, this branch
    # set when expanded: the mover's options
    expanded: bool = False
    pos: np.ndarray | None = None                # (A, T+1, 3) the mover's primitives' tracks
    hdg: np.ndarray | None = None                # (A, T+1)
    gate: np.ndarray | None = None               # (A,) sample index of the landing-gate crossing, 0 for none
    valid: np.ndarray | None = None              # (A,) moves not pruned
    p_s: np.ndarray | None = None                # (A,) social prior
    p_r: np.ndarray | None = None                # (A,) reference prior
    value: float | None = None                   # the cost-map value found on expansion
    # the search's statistics (Eq. 5-7)
    visits: int = 0                              # N(s)
    edge_visits: np.ndarray | None = None        # (A,) N(s, a)
    q: np.ndarray | None = None                  # (A,) mean backed-up value
    p_r_mean: np.ndarray | None = None           # (A,) mean reference term of the path below (P_R, Eq. 6)
    children: dict[int, Node] = field(default_factory=dict)
