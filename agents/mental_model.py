"""The mental model (thesis 4.6.1): what this agent believes of the others.

For each peer: its current intention (position, target, visible vertices and
inspected facets, from its FVL), its last reported contribution and gain, its
status in each round, its seniority number once known.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scene.types import BoolArray, FloatArray


@dataclass
class Intention:
    position: FloatArray
    target: str
    visible: BoolArray
    inspected: BoolArray


@dataclass
class PeerState:
    intention: Intention | None = None
    contribution: float = 0.0
    gain: float = 0.0
    seniority: float | None = None
    terminated: bool = False
    status: dict[int, str] = field(default_factory=dict)
    """round -> type of the status message (FVL, ALU or FP) the peer sent in that round."""
    quiet: dict[int, int] = field(default_factory=dict)
    """round -> the quiet count of the peer's FP that round (local protocol; absent: 0)."""
    last_status_id: int = 0
    """msg_id of the peer's latest status message: what a NAK disagrees with."""


@dataclass
class MentalModel:
    n_vertices: int
    n_faces: int
    peers: dict[str, PeerState] = field(default_factory=dict)

    def peer(self, agent_id: str) -> PeerState:
        known = self.peers.get(agent_id)
        if known is None:  # not setdefault: a new PeerState per call, thousands a round with 64 agents
            known = self.peers[agent_id] = PeerState()
        return known

    def drop(self, agent_id: str) -> None:
        self.peers.pop(agent_id, None)

    def intentions(self) -> dict[str, Intention]:
        return {name: p.intention for name, p in sorted(self.peers.items()) if p.intention is not None}

    def others_visible(self) -> BoolArray:
        union = np.zeros(self.n_vertices, dtype=bool)
        for intention in self.intentions().values():
            union |= intention.visible
        return union

    def others_inspected(self) -> BoolArray:
        union = np.zeros(self.n_faces, dtype=bool)
        for intention in self.intentions().values():
            union |= intention.inspected
        return union

    def positions(self) -> FloatArray:
        """(k, 3) float: intended positions of the peers with an intention, by id."""
        intentions = self.intentions()
        return np.array([i.position for i in intentions.values()]).reshape(-1, 3)
