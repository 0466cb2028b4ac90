"""The action history (thesis 4.6.2): every position this agent chose, its utility, and the agents
that were in conflict with it; N_c of eq 4.6 is read from here."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scene.types import FloatArray


@dataclass
class ActionRecord:
    round: int
    action: int
    position: tuple[float, float, float]
    utility: float
    conflicts: set[str] = field(default_factory=set)


@dataclass
class ActionHistory:
    records: list[ActionRecord] = field(default_factory=list)

    def record(self, round_: int, action: int, position, utility: float) -> None:
        self.records.append(ActionRecord(round_, action, tuple(map(float, position)), utility))

    def note_conflicts(self, peers: set[str]) -> None:
        if self.records:
            self.records[-1].conflicts |= peers

    def conflict_counts(self, positions: FloatArray, radius: float) -> np.ndarray:
        """(n,) int: for each position, how many distinct agents were in conflict with a past choice
        within ``radius`` of it."""
        counts = np.zeros(len(positions), dtype=np.int64)
        for record in self.records:
            if not record.conflicts:
                continue
            near = np.linalg.norm(positions - np.asarray(record.position), axis=1) < max(radius, 1e-9)
            counts[near] += len(record.conflicts)
        return counts
