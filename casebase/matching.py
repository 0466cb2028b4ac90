"""Recalling a case (thesis 4.9, widened): the stored scene whose *targets* match the current ones up to
a rigid transform, whatever happened to the occluders.

A case matches when its targets are the current targets (names, vertex and face counts, areas) and a
rigid transform carries its target centroids onto the current ones (within the tolerance). The
transform (Kabsch) is fitted on the targets and on every occluder that still agrees (same name and
shape, carried to where it now is); with fewer than three such points it is a turn about the vertical
and a shift (a cell's parts move on the floor), or a shift alone. Among the matching cases the most
similar wins, by a documented measure: the share of occluders that agree (of the larger of the two
scenes' occluder counts; 1 when neither has any), then the smaller shift of the target centroids
(the case of the same placement before a moved one), then the newer case.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from casebase.store import Case
from scene.signature import Signature


def kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (3, 3) and translation t (3,) minimising |R source + t - target| (proper rotation).

    Three or more points not on a line: Kabsch's rotation. Otherwise the rotation about z that turns the
    points' horizontal spread onto the target's (the identity for a single point).
    """
    source_mean, target_mean = source.mean(axis=0), target.mean(axis=0)
    a, b = source - source_mean, target - target_mean
    if len(source) >= 3 and np.linalg.matrix_rank(a, tol=1e-9) >= 2:
        u, _, vt = np.linalg.svd(a.T @ b)
        d = np.sign(np.linalg.det(vt.T @ u.T))
        rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    else:
        # the angle of the summed horizontal cross and dot products: exact for two points, 0 for one
        angle = np.arctan2(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
        c, s = np.cos(angle), np.sin(angle)
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rotation, target_mean - rotation @ source_mean


@dataclass(frozen=True)
class Recall:
    case: Case
    rotation: np.ndarray
    translation: np.ndarray
    agreement: float = 1.0
    """Share of occluders that agree (the measure cases are ranked by)."""

    @property
    def position(self) -> np.ndarray:
        """The stored camera position, carried into the current scene."""
        return self.carried(self.case.position)

    def carried(self, position) -> np.ndarray:
        """A stored position (3,), carried into the current scene."""
        return self.rotation @ np.asarray(position, dtype=np.float64) + self.translation

    def unmoved(self, current: Signature, tolerance_m: float = 1e-3) -> bool:
        """Whether the case was stored in the current scene as it stands (every object the same, none
        moved): a repeated run, whose stored arrangement is where this scene's negotiation ended."""
        stored = self.case.signature
        return stored.same_scene(current, tolerance_m) and bool(
            np.allclose(stored.centroids, current.centroids, atol=tolerance_m, rtol=0.0))


def _same_targets(stored: Signature, current: Signature, tolerance: float) -> list[tuple[int, int]] | None:
    """(stored index, current index) of every target, if the targets are the same objects, else None."""
    if not stored.targets or stored.targets != current.targets:
        return None
    pairs = [(stored.index(name), current.index(name)) for name in current.targets]
    return pairs if all(stored.same_shape(i, current, j, tolerance) for i, j in pairs) else None


def match(case: Case, current: Signature, tolerance_m: float = 1e-3) -> tuple[Recall, float] | None:
    """The recall of ``case`` in the current scene and the shift of its target centroids, or None."""
    stored = case.signature
    targets = _same_targets(stored, current, tolerance_m)
    if targets is None:  # a case of old, without its targets: the thesis's exact match of every object
        if not stored.same_scene(current, tolerance_m):
            return None
        rotation, translation = kabsch(stored.centroids, current.centroids)
        return Recall(case, rotation, translation), float(np.linalg.norm(stored.centroids - current.centroids))
    target_names = set(current.targets)
    occluders = [(stored.index(name), current.index(name)) for name in current.names
                 if name not in target_names and name in stored.names
                 and stored.same_shape(stored.index(name), current, current.index(name), tolerance_m)]
    agreeing = _agreeing(stored, current, targets, occluders, tolerance_m)
    points = targets + agreeing
    rotation, translation = kabsch(stored.centroids[[i for i, _ in points]], current.centroids[[j for _, j in points]])
    carried = stored.centroids[[i for i, _ in targets]] @ rotation.T + translation
    if not np.allclose(carried, current.centroids[[j for _, j in targets]], atol=tolerance_m, rtol=0.0):
        return None  # the targets themselves moved apart: not the same part set
    n_occluders = max(len(stored.names) - len(targets), len(current.names) - len(targets))
    agreement = len(agreeing) / n_occluders if n_occluders else 1.0
    shift = float(np.linalg.norm(stored.centroids[[i for i, _ in targets]] - current.centroids[[j for _, j in targets]]))
    return Recall(case, rotation, translation, agreement), shift


def _agreeing(stored: Signature, current: Signature, targets: list, occluders: list, tolerance: float) -> list:
    """The occluders of the same name and shape that the transform of the targets and of the others
    carries onto where they now are: fitted on all, then again without those that do not fit."""
    points = targets + occluders
    for _ in range(2):
        rotation, translation = kabsch(stored.centroids[[i for i, _ in points]], current.centroids[[j for _, j in points]])
        fits = [(i, j) for i, j in occluders
                if np.linalg.norm(rotation @ stored.centroids[i] + translation - current.centroids[j]) <= tolerance]
        if len(fits) == len(points) - len(targets):
            return fits
        points = targets + fits
    return fits


def recall(cases: list[Case], current: Signature, tolerance_m: float = 1e-3) -> Recall | None:
    """The most similar matching case (module docstring), carried into the current scene, or None."""
    matches = [(found, shift, -k) for k, case in enumerate(cases)
               if (hit := match(case, current, tolerance_m)) is not None for found, shift in [hit]]
    if not matches:
        return None
    return max(matches, key=lambda m: (m[0].agreement, -m[1], -m[2]))[0]
