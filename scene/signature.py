"""Scene features a case is recognised by (thesis 4.9): per object its vertex count, face count and
surface area; all centroid separations (orientation-invariant); the centroids themselves (which
tell one placement of the scene from another); and which objects are the targets (a case is recalled
for the same targets among other occluders: casebase/matching.py)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # an agent receives signatures from the scene server, and never loads meshes itself
    from scene.model import SceneModel


@dataclass(frozen=True)
class Signature:
    """names : object names, sorted; counts : (k, 2) int vertices, faces; areas : (k,) m^2;
    centroids : (k, 3) metres; separations : (k, k) metres."""

    names: tuple[str, ...]
    counts: np.ndarray
    areas: np.ndarray
    centroids: np.ndarray
    targets: tuple[str, ...] = ()
    """The target objects' names, sorted (empty in cases stored before targets were recorded)."""

    @property
    def separations(self) -> np.ndarray:
        return np.linalg.norm(self.centroids[:, None] - self.centroids[None], axis=2)

    def to_json(self) -> dict:
        return {"names": list(self.names), "counts": self.counts.tolist(), "areas": self.areas.tolist(),
                "centroids": self.centroids.tolist(), "targets": list(self.targets)}

    @classmethod
    def from_json(cls, data: dict) -> "Signature":
        return cls(tuple(data["names"]), np.asarray(data["counts"], dtype=np.int64).reshape(-1, 2),
                   np.asarray(data["areas"], dtype=np.float64), np.asarray(data["centroids"], dtype=np.float64).reshape(-1, 3),
                   tuple(data.get("targets", ())))

    def index(self, name: str) -> int:
        return self.names.index(name)

    def same_shape(self, i: int, other: "Signature", j: int, tolerance: float) -> bool:
        """Object ``i`` here and ``j`` there: the same name, vertex and face counts, and area (relative)."""
        return (self.names[i] == other.names[j] and np.array_equal(self.counts[i], other.counts[j])
                and bool(np.isclose(self.areas[i], other.areas[j], rtol=tolerance, atol=0.0)))

    def same_scene(self, other: "Signature", tolerance_m: float = 1e-3) -> bool:
        """The thesis's exact match of the general features and the centroid separations, within a tolerance
        (metres for lengths, relative for areas); independent of where the scene stands."""
        if self.names != other.names or not np.array_equal(self.counts, other.counts):
            return False
        if not np.allclose(self.areas, other.areas, rtol=tolerance_m, atol=0.0):
            return False
        return bool(np.allclose(self.separations, other.separations, atol=tolerance_m, rtol=0.0))


def signature_of(scene: SceneModel) -> Signature:
    objects = sorted(scene.objects, key=lambda obj: obj.name)
    return Signature(
        names=tuple(obj.name for obj in objects),
        counts=np.array([[len(obj.mesh.vertices), len(obj.mesh.faces)] for obj in objects], dtype=np.int64),
        areas=np.array([obj.mesh.area for obj in objects]),
        centroids=np.array([obj.mesh.centroid for obj in objects]),
        targets=tuple(obj.name for obj in objects if obj.is_target),
    )
