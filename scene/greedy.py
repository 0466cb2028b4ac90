"""Centralised sequential greedy placement: each camera in turn takes the action
with the largest marginal inspected area that conflicts with no earlier choice.

The classic (1 - 1/e) baseline for coverage, a monotone submodular objective.
"""
from __future__ import annotations

import numpy as np

from scene.evaluation import Placement
from scene.problem import Problem


def greedy_placement(problem: Problem) -> list[Placement]:
    targets = problem.scene.targets
    spec = problem.scenario.utility
    covered = np.zeros(targets.n_faces, dtype=bool)
    chosen: list[tuple[np.ndarray, float]] = []
    placements = []
    for camera in problem.scenario.cameras:
        model = problem.model_of(camera)
        table = problem.features(camera.entry)
        inspected = table.inspected_matrix()  # (C * T, F)
        gain = (inspected & ~covered) @ targets.face_areas
        positions = np.repeat(table.positions, table.n_targets, axis=0)
        for position, radius in chosen:
            distance = np.linalg.norm(positions - position, axis=1)
            gain[(distance < spec.min_separation) | (distance < radius + model.body_radius)] = -np.inf
        best = int(np.argmax(gain))  # ties: the lowest action id, so the result is reproducible
        covered |= inspected[best]
        chosen.append((positions[best], model.body_radius))
        target = targets.names[best % table.n_targets]
        placements.append(Placement(camera.id, tuple(map(float, positions[best])), target))
    return placements
