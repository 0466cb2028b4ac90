"""The facets each action of a camera entry inspects, as compressed rows: all a planner of coverage
needs of a feature table, in memory that follows what the actions inspect (scene/coverage_table.py
computes them without the full table). Plain numpy."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scene.feature_table import FeatureTable
from scene.npz import dataclass_to_npz, npz_fields
from scene.types import FloatArray, IntArray, PackedBits


@dataclass(frozen=True)
class InspectedRows:
    """The inspected facets of every action a = c * T + t (candidate c looking at target t).

    positions : (C, 3) float, metres
    offsets : (C * T + 1,) int64 into ``facets``
    facets : (nnz,) int32, each row's facet ids, increasing
    """

    positions: FloatArray
    n_targets: int
    n_faces: int
    offsets: IntArray
    facets: np.ndarray

    @property
    def n_actions(self) -> int:
        return len(self.offsets) - 1

    @property
    def nbytes(self) -> int:
        return self.positions.nbytes + self.offsets.nbytes + self.facets.nbytes

    def packed(self) -> PackedBits:
        """(C, T, ceil(F / 8)) uint8: the rows as :attr:`FeatureTable.inspected` packs them."""
        dense = np.zeros((self.n_actions, self.n_faces), dtype=bool)
        dense[np.repeat(np.arange(self.n_actions), np.diff(self.offsets)), self.facets] = True
        return np.packbits(dense, axis=-1).reshape(len(self.positions), self.n_targets, -1)

    @classmethod
    def of_table(cls, table: FeatureTable) -> "InspectedRows":
        """The rows of a full table's ``inspected`` bits."""
        action, facet = np.nonzero(table.inspected_matrix())
        counts = np.bincount(action, minlength=table.n_candidates * table.n_targets)
        return cls(table.positions, table.n_targets, table.n_faces,
                   np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), facet.astype(np.int32))

    def to_bytes(self) -> bytes:
        return dataclass_to_npz(self)

    @classmethod
    def from_bytes(cls, payload: bytes) -> "InspectedRows":
        values = npz_fields(cls, payload)
        for name in ("n_targets", "n_faces"):
            values[name] = int(values[name])
        return cls(**values)
