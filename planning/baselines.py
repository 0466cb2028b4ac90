"""Baseline placements, all judged by the same evaluation code (``scene.evaluation.evaluate``).

- sequential greedy: each camera in turn takes the action with the largest marginal inspected area that
  conflicts with no earlier choice (the classic (1 - 1/e) bound for monotone submodular coverage);
- random: each camera a uniformly random action clear of the earlier choices;
- selfish: each camera its own best action alone (eq 4.3), conflicts resolved in camera order by
  taking the next best clear action.
"""
from __future__ import annotations

import numpy as np

from scene.conflict import conflict_limit
from planning.instance import complete, greedy_actions, instance_of, placements_of
from scene.evaluation import Placement
from scene.problem import Problem


class _Chooser:
    """Walks the cameras in order, keeping the chosen positions for the conflict rule (SPEC 3.6)."""

    def __init__(self, problem: Problem):
        self.problem = problem
        self.spec = problem.scenario.utility
        self.chosen: list[tuple[np.ndarray, float]] = []
        self.placements: list[Placement] = []

    def clear(self, camera) -> tuple[np.ndarray, np.ndarray]:
        """Positions (A, 3) of the camera's actions and a mask (A,) of those that conflict with none chosen."""
        table = self.problem.features(camera.entry)
        positions = np.repeat(table.positions, table.n_targets, axis=0)
        ok = np.ones(len(positions), dtype=bool)
        radius = self.problem.model_of(camera).body_radius
        for position, other in self.chosen:
            distance = np.linalg.norm(positions - position, axis=1)
            ok &= distance >= conflict_limit(self.spec.min_separation, radius, other)
        return positions, ok

    def take(self, camera, positions: np.ndarray, action: int) -> None:
        names = self.problem.scene.targets.names
        self.chosen.append((positions[action], self.problem.model_of(camera).body_radius))
        self.placements.append(Placement(camera.id, tuple(map(float, positions[action])), names[action % len(names)]))


def greedy_placement(problem: Problem) -> list[Placement]:
    """Sequential greedy; NoArrangement if it cannot place every camera."""
    instance = instance_of(problem)
    return placements_of(problem, complete(instance, greedy_actions(instance), "greedy"))


def random_placement(problem: Problem, seed: int) -> list[Placement]:
    chooser = _Chooser(problem)
    rng = np.random.default_rng(seed)
    for camera in problem.scenario.cameras:
        positions, ok = chooser.clear(camera)
        chooser.take(camera, positions, int(rng.choice(np.flatnonzero(ok))))
    return chooser.placements


def selfish_placement(problem: Problem) -> list[Placement]:
    chooser = _Chooser(problem)
    for camera in problem.scenario.cameras:
        mu = problem.features(camera.entry).local_utility(problem.scenario.utility.beta).reshape(-1)
        positions, ok = chooser.clear(camera)
        chooser.take(camera, positions, int(np.argmax(np.where(ok, mu, -np.inf))))
    return chooser.placements
