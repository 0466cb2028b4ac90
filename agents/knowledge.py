"""The agent's knowledge base (thesis 4.5.3): the feature data of its own camera, fetched once
from the scene server, as flat per-action arrays (action a = candidate a // T looking at target a % T)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.bit_rows import BitRows
from scene.client import SceneClient
from scene.feature_table import FeatureTable
from scene.target_set import TargetSet
from scene.types import FloatArray, IntArray
from scene.utility import local_utility

FETCHED = ("visible", "inspected", "counts")
"""What an agent takes of its feature table: the bits it tells the others and sums, and the counts of eq 4.3."""


@dataclass(frozen=True)
class KnowledgeBase:
    """candidates : (C, 3) float, metres, the camera's viewpoints; positions : (A, 3) float, metres, each
    action's (A = C x T); target : (A,) int; mu : (A,) float, eq 4.3 points;
    visible : A rows of V vertex bits; inspected : A rows of F facet bits (agents/bit_rows.py: an
    action sees a few percent of the facets, so "area each action would add" is a sum over set bits,
    100x faster than a dense product at 20,000 actions).
    """

    targets: TargetSet
    candidates: FloatArray
    positions: FloatArray
    target: IntArray
    mu: FloatArray
    visible: BitRows
    inspected: BitRows

    @classmethod
    def from_table(cls, targets: TargetSet, table: FeatureTable, beta: tuple[float, ...]) -> "KnowledgeBase":
        return cls.from_arrays(targets, {name: getattr(table, name) for name in ("positions", *FETCHED)}, beta)

    @classmethod
    def from_arrays(cls, targets: TargetSet, arrays: dict[str, np.ndarray], beta: tuple[float, ...]) -> "KnowledgeBase":
        """From ``positions`` and the :data:`FETCHED` arrays of a feature table (scene/feature_table.py)."""
        counts = arrays["counts"]
        n_candidates, n_targets = counts.shape[:2]
        n_actions = n_candidates * n_targets
        return cls(
            targets=targets,
            candidates=arrays["positions"],
            positions=np.repeat(arrays["positions"], n_targets, axis=0),
            target=np.tile(np.arange(n_targets), n_candidates),
            mu=local_utility(counts.reshape(-1, 5), targets, beta),
            visible=BitRows.from_packed(arrays["visible"].reshape(n_actions, -1), targets.n_vertices),
            inspected=BitRows.from_packed(arrays["inspected"].reshape(n_actions, -1), targets.n_faces),
        )

    @classmethod
    def fetch(cls, client: SceneClient, entry: int, beta: tuple[float, ...]) -> "KnowledgeBase":
        targets = client.targets()
        candidates = client.candidates(entry)
        return cls.from_arrays(targets, client.feature_arrays(entry, len(candidates), FETCHED), beta)

    @property
    def n_actions(self) -> int:
        return len(self.positions)

    def by_action(self, per_candidate: np.ndarray) -> np.ndarray:
        """Rows per candidate (C, ...) as rows per action (A, ...): what depends on the position only is
        computed T times fewer (distances to the others were 60% of a 16-camera thesis run)."""
        return np.repeat(per_candidate, len(self.targets.names), axis=0)

    def target_name(self, action: int) -> str:
        return self.targets.names[int(self.target[action])]

    def look_at(self, action: int) -> FloatArray:
        return self.targets.centroids[int(self.target[action])]
