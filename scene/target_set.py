"""The target set (SPEC 3): every target's vertices, edges and facets with ids, as plain arrays (what the
scene server sends an agent; no mesh library needed to hold it)."""
from __future__ import annotations

from dataclasses import dataclass

from scene.npz import dataclass_to_npz, npz_fields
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

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def target_index(self, name: str) -> int:
        return self.names.index(name)

    def to_bytes(self) -> bytes:
        return dataclass_to_npz(self)

    @classmethod
    def from_bytes(cls, payload: bytes) -> "TargetSet":
        values = npz_fields(cls, payload)
        values["names"] = tuple(str(name) for name in values["names"])
        return cls(**values)
