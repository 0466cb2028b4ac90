"""Recalling a case (thesis 4.9, plus a rigid transform): the stored scenes that match the current one
exactly, then the one whose centroids are closest; Kabsch's rotation and translation from its
centroids to the current ones maps the stored camera position into the current scene."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scene.signature import Signature
from casebase.store import Case


def kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (3, 3) and translation t (3,) minimising |R source + t - target| (proper rotation).

    With fewer than three points, or collinear ones, the rotation is not determined: translation only.
    """
    source_mean, target_mean = source.mean(axis=0), target.mean(axis=0)
    a, b = source - source_mean, target - target_mean
    if len(source) < 3 or np.linalg.matrix_rank(a, tol=1e-9) < 2:
        return np.eye(3), target_mean - source_mean
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rotation, target_mean - rotation @ source_mean


@dataclass(frozen=True)
class Recall:
    case: Case
    rotation: np.ndarray
    translation: np.ndarray

    @property
    def position(self) -> np.ndarray:
        """The stored camera position, carried into the current scene."""
        return self.carried(self.case.position)

    def carried(self, position) -> np.ndarray:
        """A stored position (3,), carried into the current scene."""
        return self.rotation @ np.asarray(position, dtype=np.float64) + self.translation


def recall(cases: list[Case], current: Signature, tolerance_m: float = 1e-3) -> Recall | None:
    matching = [case for case in cases if case.signature.same_scene(current, tolerance_m)]
    if not matching:
        return None
    best = min(matching, key=lambda case: float(np.linalg.norm(case.signature.centroids - current.centroids)))
    rotation, translation = kabsch(best.signature.centroids, current.centroids)
    return Recall(best, rotation, translation)
