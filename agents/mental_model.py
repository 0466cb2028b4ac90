"""The mental model (thesis 4.6.1): what this agent believes of the others.

For each peer: its current intention (position, target, visible vertices and
inspected facets, from its FVL), its last reported contribution and gain, its
status in each round, its seniority number once known.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scene.ragged import union_mask
from scene.types import BoolArray, FloatArray, IntArray


@dataclass
class Intention:
    """A peer's announced action. visible, inspected : the ids of its vertices and facets, increasing
    (an FVL's lists): a few hundred each, where dense rows of the whole target set took 28 KB a peer
    (2.4 MB a camera at a 256-camera plant)."""

    position: FloatArray
    target: str
    visible: IntArray
    inspected: IntArray


@dataclass
class PeerState:
    intention: Intention | None = None
    contribution: float = 0.0
    gain: float = 0.0
    proposal: int | None = None
    """The row of its entry's action table its last ALU proposed (local protocol, coverage mode)."""
    seniority: float | None = None
    status: dict[int, str] = field(default_factory=dict)
    """round -> type of the status message (FVL, ALU or FP) the peer sent in that round."""
    quiet: dict[int, int] = field(default_factory=dict)
    """round -> the quiet count of the peer's FP that round (local protocol; absent: 0)."""
    last_status_id: int = 0
    """msg_id of the peer's latest status message: what a NAK disagrees with."""

    def forget_before(self, round_: int) -> None:
        """Drop the statuses and quiet counts of rounds before ``round_`` but the newest status: the core
        reads those of its last round, its current one and the newest (where to re-enter). Kept, they
        were a dict entry a round a peer: 10,000 cameras of ~100 neighbours over ~50 rounds."""
        if len(self.status) > 2:
            newest = max(self.status)
            self.status = {r: kind for r, kind in self.status.items() if r >= round_ or r == newest}
        if len(self.quiet) > 2:
            self.quiet = {r: count for r, count in self.quiet.items() if r >= round_}


@dataclass
class MentalModel:
    n_vertices: int
    n_faces: int
    peers: dict[str, PeerState] = field(default_factory=dict)
    terminated: set[str] = field(default_factory=set)
    """The peers that sent TERM: a set, since every tick asks (the per-peer look-ups of 100 neighbours
    were a fifth of a 256-camera simulation)."""

    def peer(self, agent_id: str) -> PeerState:
        known = self.peers.get(agent_id)
        if known is None:  # not setdefault: a new PeerState per call, thousands a round with 64 agents
            known = self.peers[agent_id] = PeerState()
        return known

    def forget_before(self, round_: int) -> None:
        """Every peer's :meth:`PeerState.forget_before`."""
        for peer in self.peers.values():
            peer.forget_before(round_)

    def drop(self, agent_id: str) -> None:
        self.peers.pop(agent_id, None)
        self.terminated.discard(agent_id)

    def intentions(self) -> dict[str, Intention]:
        return {name: p.intention for name, p in sorted(self.peers.items()) if p.intention is not None}

    def others_visible(self) -> BoolArray:
        """(V,) bool: the vertices some peer's intention sees."""
        return union_mask([i.visible for i in self.intentions().values()], self.n_vertices)

    def others_inspected(self) -> IntArray:
        """The facet ids the peers' intentions inspect, intention after intention (repeats kept): a few
        thousand, where a mask of the whole target set was as large as the floor."""
        held = [i.inspected for i in self.intentions().values()]
        return np.concatenate(held) if held else np.zeros(0, dtype=np.int32)

    def intend(self, agent_id: str, position, target: str, visible, inspected) -> None:
        """Record a peer's intention from the ids it announced (those outside the target set dropped)."""
        self.peer(agent_id).intention = Intention(np.asarray(position, dtype=np.float64), target,
                                                  _ids(visible, self.n_vertices), _ids(inspected, self.n_faces))

    def positions(self) -> FloatArray:
        """(k, 3) float: intended positions of the peers with an intention, by id."""
        intentions = self.intentions()
        return np.array([i.position for i in intentions.values()]).reshape(-1, 3)


def _ids(values, width: int) -> IntArray:
    """Announced ids, increasing, without repeats and without those outside [0, width)."""
    values = np.asarray(values, dtype=np.int64).reshape(-1)
    values = values[(values >= 0) & (values < width)]
    if not (values[1:] > values[:-1]).all():  # an FVL's lists are increasing already: no sort then
        values = np.unique(values)
    return values.astype(np.int32)
