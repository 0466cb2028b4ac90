"""The feature table of one camera model (thesis tables 4.1/4.2): packed bit rows per action, their
counts, and the conversions every reader needs. Plain numpy, so that an agent holding tables does not
import the geometry engine that computes them (scene/features.py)."""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from scene.npz import arrays_to_npz, dataclass_to_npz, npz_fields
from scene.types import BoolArray, FloatArray, PackedBits
from scene.utility import points

COUNT_NAMES = ("VIS", "FOV", "DOF", "RES", "FOR")
"""Columns of :attr:`FeatureTable.counts`: V_vis, V_fov, V_dof, E_res, F_or (eq 4.3)."""

PACKED_NAMES = ("in_view", "visible", "in_focus", "resolved", "oriented", "inspected")
ARRAY_NAMES = PACKED_NAMES + ("counts",)
"""The per-candidate arrays a reader may ask the scene server for, one by one."""


@dataclass(frozen=True)
class FeatureTable:
    """Features of every action of one camera model.

    positions : (C, 3) float, metres, the candidate viewpoints
    look_at : (T, 3) float, metres, target centroids
    in_view, visible, in_focus : (C, T, ceil(V/8)) uint8, packed vertex bits
    resolved : (C, T, ceil(E/8)) uint8, packed edge bits
    oriented : (C, ceil(F/8)) uint8, packed facet bits (independent of T)
    inspected : (C, T, ceil(F/8)) uint8, packed facet bits
    counts : (C, T, 5) int32, columns :data:`COUNT_NAMES`
    """

    positions: FloatArray
    look_at: FloatArray
    n_vertices: int
    n_edges: int
    n_faces: int
    in_view: PackedBits
    visible: PackedBits
    in_focus: PackedBits
    resolved: PackedBits
    oriented: PackedBits
    inspected: PackedBits
    counts: np.ndarray

    @property
    def n_candidates(self) -> int:
        return len(self.positions)

    @property
    def n_targets(self) -> int:
        return len(self.look_at)

    def bits(self, name: str, candidate: int, target: int | None = None) -> BoolArray:
        """Unpacked bit row of one action (or one candidate, for ``oriented``)."""
        packed = getattr(self, name)
        row = packed[candidate] if name == "oriented" else packed[candidate, target]
        length = {"resolved": self.n_edges, "oriented": self.n_faces, "inspected": self.n_faces}.get(name, self.n_vertices)
        return np.unpackbits(row, count=length).astype(bool)

    def local_utility(self, beta: tuple[float, ...]) -> FloatArray:
        """(C, T) float, points: mu of eq 4.3 for every action."""
        return points(self.counts, self.n_vertices, self.n_edges, self.n_faces, beta)

    def inspected_matrix(self) -> BoolArray:
        """(C * T, F) bool: inspected facets of action ``c * T + t``."""
        flat = self.inspected.reshape(self.n_candidates * self.n_targets, -1)
        return np.unpackbits(flat, axis=1, count=self.n_faces).astype(bool)

    def subset(self, candidates: np.ndarray) -> "FeatureTable":
        """The rows of some candidates (ids into :attr:`positions`)."""
        rows = np.asarray(candidates, dtype=np.int64)
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in ("positions", *PACKED_NAMES, "counts"):
            values[name] = values[name][rows]
        return FeatureTable(**values)

    def to_bytes(self, names: tuple[str, ...] | None = None) -> bytes:
        """npz of the whole table, or of ``positions`` and the arrays ``names`` only (what a reader needs)."""
        if names is None:
            return dataclass_to_npz(self)
        return arrays_to_npz(**{name: getattr(self, name) for name in ("positions", *names)})

    @classmethod
    def from_bytes(cls, payload: bytes) -> "FeatureTable":
        values = npz_fields(cls, payload)
        for name in ("n_vertices", "n_edges", "n_faces"):
            values[name] = int(values[name])
        return cls(**values)

    @property
    def nbytes(self) -> int:
        arrays = (self.in_view, self.visible, self.in_focus, self.resolved, self.oriented, self.inspected, self.counts)
        return sum(a.nbytes for a in arrays) + self.positions.nbytes
