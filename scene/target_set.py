"""The target set (SPEC 3): every target's vertices, edges and facets with ids, as plain arrays (what the
scene server sends an agent; no mesh library needed to hold it)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, fields
from functools import cached_property

import numpy as np

from scene.npz import arrays_to_npz, npz_fields
from scene.types import FloatArray, IntArray


@dataclass(frozen=True)
class TargetSet:
    """All targets together (SPEC 3): vertices, edges and facets with ids.

    vertices : (V, 3) float, metres
    faces : (F, 3) int, into ``vertices``
    edges : (E, 2) int, distinct undirected edges
    face_edges : (F, 3) int, into ``edges``
    face_normals : (F, 3) float, outward unit normals
    face_areas : (F,) float, square metres
    face_target : (F,) int, index into ``names``
    centroids : (T, 3) float, area-weighted surface centroid of each target
    weights : (T,) float, what a square metre of each target is worth (``scene.weights``; default 1):
        the valuation of coverage mode, never the geometry (no table depends on it)
    """

    names: tuple[str, ...]
    vertices: FloatArray
    faces: IntArray
    edges: IntArray
    face_edges: IntArray
    face_normals: FloatArray
    face_areas: FloatArray
    face_target: IntArray
    centroids: FloatArray
    weights: FloatArray | None = None

    def __post_init__(self) -> None:
        if self.weights is None:
            object.__setattr__(self, "weights", np.ones(len(self.names)))

    @cached_property
    def face_values(self) -> FloatArray:
        """(F,) float: each facet's area times its target's weight, square metres; ``face_areas`` itself
        when every weight is 1 (so unweighted scenes value coverage to the bit as before)."""
        if self.unweighted:
            return self.face_areas
        return self.face_areas * self.weights[self.face_target]

    @cached_property
    def total_area(self) -> float:
        """The whole target area, square metres: coverage points' unit (100 points: all of it)."""
        return float(self.face_areas.sum())

    @property
    def unweighted(self) -> bool:
        return bool(np.all(self.weights == 1.0))

    def with_weights(self, weights: dict[str, float]) -> "TargetSet":
        """This target set with the named targets' weights replaced (the others kept)."""
        values = self.weights.copy()
        for name, weight in weights.items():
            values[self.target_index(name)] = weight
        return dataclasses.replace(self, weights=values)

    def weight_of(self) -> dict[str, float]:
        return {name: float(w) for name, w in zip(self.names, self.weights)}

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    @cached_property
    def index_of(self) -> dict[str, int]:
        """name -> its index in ``names`` (the first, as ``names.index`` gives it): a look-up, where a
        search of 2,500 names for each of 10,000 cameras was a pass over the floor for each."""
        index: dict[str, int] = {}
        for t, name in enumerate(self.names):
            index.setdefault(name, t)
        return index

    def target_index(self, name: str) -> int:
        """ValueError for a name that is no target, as ``names.index`` says it."""
        try:
            return self.index_of[name]
        except KeyError:
            raise ValueError(f"{name!r} is not in the target set") from None

    def to_bytes(self, geometry_only: bool = False) -> bytes:
        """As npz; ``geometry_only``: without the weights (what the feature tables depend on: the table
        cache's key, the same bytes as before targets had weights)."""
        skipped = ("weights",) if geometry_only else ()
        return arrays_to_npz(**{f.name: getattr(self, f.name) for f in fields(self) if f.name not in skipped})

    @classmethod
    def from_bytes(cls, payload: bytes) -> "TargetSet":
        values = npz_fields(cls, payload)
        values["names"] = tuple(str(name) for name in values["names"])
        return cls(**values)
