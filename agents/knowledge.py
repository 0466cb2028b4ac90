"""The agent's knowledge base (thesis 4.5.3): the feature data of its own camera, fetched once
from the scene server, as flat per-action arrays (action a = candidate a // T looking at target a % T)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse

from scene.client import SceneClient
from scene.features import FeatureTable
from scene.model import TargetSet
from scene.types import BoolArray, FloatArray, IntArray
from scene.utility import local_utility


@dataclass(frozen=True)
class KnowledgeBase:
    """positions : (A, 3) float, metres; target : (A,) int; mu : (A,) float, eq 4.3 points;
    visible : (A, V) bool; inspected : (A, F) bool.

    ``visible_rows`` and ``inspected_rows`` hold the same bits as sparse (A, V) and (A, F) float
    matrices: an action sees a few percent of the facets, so "area each action would add" is a
    sparse product, 100x faster than the dense one at 20,000 actions.
    """

    targets: TargetSet
    positions: FloatArray
    target: IntArray
    mu: FloatArray
    visible: BoolArray
    inspected: BoolArray
    visible_rows: sparse.csr_array
    inspected_rows: sparse.csr_array

    @classmethod
    def from_table(cls, targets: TargetSet, table: FeatureTable, beta: tuple[float, ...]) -> "KnowledgeBase":
        n_targets = table.n_targets
        flat_visible = table.visible.reshape(table.n_candidates * n_targets, -1)
        visible = np.unpackbits(flat_visible, axis=1, count=table.n_vertices).astype(bool)
        inspected = table.inspected_matrix()
        return cls(
            targets=targets,
            positions=np.repeat(table.positions, n_targets, axis=0),
            target=np.tile(np.arange(n_targets), table.n_candidates),
            mu=local_utility(table.counts.reshape(-1, 5), targets, beta),
            visible=visible,
            inspected=inspected,
            visible_rows=sparse.csr_array(visible, dtype=np.float64),
            inspected_rows=sparse.csr_array(inspected, dtype=np.float64),
        )

    @classmethod
    def fetch(cls, client: SceneClient, entry: int, beta: tuple[float, ...]) -> "KnowledgeBase":
        targets = client.targets()
        candidates = client.candidates(entry)
        return cls.from_table(targets, client.features(entry, len(candidates)), beta)

    @property
    def n_actions(self) -> int:
        return len(self.positions)

    def target_name(self, action: int) -> str:
        return self.targets.names[int(self.target[action])]

    def look_at(self, action: int) -> FloatArray:
        return self.targets.centroids[int(self.target[action])]
