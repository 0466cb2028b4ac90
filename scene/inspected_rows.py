"""The facets each action of a camera entry inspects, as compressed rows: all a planner of coverage
needs of a feature table, in memory that follows what the actions inspect (scene/coverage_table.py
computes them without the full table). Plain numpy."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scene.feature_table import FeatureTable
from scene.ragged import gather, replace_rows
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

    @property
    def packs_smaller(self) -> bool:
        """Whether the rows take fewer bytes packed (a bit per facet) than as ids (4 bytes a set bit, 8 an
        offset): at 1 set bit in 32, the layout an agent holds them in (agents/bit_rows.py)."""
        return self.n_actions * ((self.n_faces + 7) // 8) <= 4 * len(self.facets) + self.offsets.nbytes

    def subset(self, candidates: IntArray) -> "InspectedRows":
        """The rows of some candidates (ids into :attr:`positions`), in their order."""
        candidates = np.asarray(candidates, dtype=np.int64)
        entries, lengths = gather(self.offsets, actions_of(candidates, self.n_targets))
        return InspectedRows(self.positions[candidates], self.n_targets, self.n_faces,
                             np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64), self.facets[entries])

    def served(self, candidates: IntArray) -> dict[str, np.ndarray]:
        """The rows of ``candidates`` as the scene server sends them: in the layout an agent holds this
        table in (``packed`` (k, T, ceil(F / 8)) uint8 if the whole table packs smaller, else ``offsets``
        and ``facets``), whatever the part alone would pack into."""
        part = self.subset(candidates)
        if self.packs_smaller:
            return {"packed": part.packed()}
        return {"offsets": part.offsets, "facets": part.facets}

    def with_rows(self, candidates: IntArray, offsets: IntArray, facets: np.ndarray) -> "InspectedRows":
        """These rows with those of ``candidates`` (ids into :attr:`positions`) replaced by ``offsets`` and
        ``facets``: theirs, candidate after candidate, target after target (as :meth:`subset` gives them)."""
        offsets, facets = replace_rows(self.offsets, self.facets, actions_of(candidates, self.n_targets), offsets,
                                       np.asarray(facets, dtype=self.facets.dtype))
        return InspectedRows(self.positions, self.n_targets, self.n_faces, offsets, facets)

    @staticmethod
    def ragged(layout) -> tuple[IntArray, np.ndarray]:
        """(offsets, facets) of rows :meth:`served` gave, ``packed`` as (rows, ceil(F / 8)) uint8 or already
        ragged."""
        if isinstance(layout, tuple):
            return layout
        rows, facets = _set_bits(layout)
        counts = np.bincount(rows, minlength=len(layout))
        return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), facets.astype(np.int32)

    def packed(self) -> PackedBits:
        """(C, T, ceil(F / 8)) uint8: the rows as :attr:`FeatureTable.inspected` packs them."""
        dense = np.zeros((self.n_actions, self.n_faces), dtype=bool)
        dense[np.repeat(np.arange(self.n_actions), np.diff(self.offsets)), self.facets] = True
        return np.packbits(dense, axis=-1).reshape(len(self.positions), self.n_targets, -1)

    @classmethod
    def from_pairs(cls, positions: FloatArray, n_targets: int, n_faces: int, action: IntArray,
                   facet: IntArray) -> "InspectedRows":
        """From (action, facet) pairs sorted by action, then facet."""
        counts = np.bincount(action, minlength=len(positions) * n_targets)
        return cls(positions, n_targets, n_faces, np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                   np.asarray(facet, dtype=np.int32))

    @classmethod
    def of_table(cls, table: FeatureTable) -> "InspectedRows":
        """The rows of a full table's ``inspected`` bits (unpacked as :func:`_set_bits` does: 0.34 s less of
        cell_16cams, on every coverage run's path)."""
        rows, facets = _set_bits(table.inspected.reshape(table.n_candidates * table.n_targets, -1))
        return cls.from_pairs(table.positions, table.n_targets, table.n_faces, rows, facets)

    def to_bytes(self) -> bytes:
        return dataclass_to_npz(self)

    @classmethod
    def from_bytes(cls, payload: bytes) -> "InspectedRows":
        values = npz_fields(cls, payload)
        for name in ("n_targets", "n_faces"):
            values[name] = int(values[name])
        return cls(**values)


def actions_of(candidates: IntArray, n_targets: int) -> IntArray:
    """(k T,) int: the actions of ``candidates`` (k,) int, candidate after candidate, target after target
    (action a is candidate a // T looking at target a % T)."""
    return (np.asarray(candidates, dtype=np.int64)[:, None] * n_targets + np.arange(n_targets)).reshape(-1)


def _set_bits(packed: np.ndarray) -> tuple[IntArray, IntArray]:
    """(row, facet) of every set bit of ``packed`` (R, ceil(F / 8)) uint8, by row then facet, unpacking
    only the bytes that hold one (the whole matrix unpacked took twice as long)."""
    rows, columns = np.nonzero(packed)
    entry, bit = np.nonzero(np.unpackbits(packed[rows, columns][:, None], axis=1))
    return rows[entry], columns[entry] * 8 + bit
