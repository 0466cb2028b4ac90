"""Exhaustive optimum of the thesis objective for up to 3 cameras, with branch-and-bound.

Objective (eq 4.4 with the overlap adjustment of eq 4.5, without P_c, which depends on history):
``sum_i w_i (mu_i - gamma 100 V_int_i / V_total)`` over conflict-free action tuples. Overlap only
lowers the sum, so ``sum_i w_i mu_i`` bounds it from above: with each camera's actions sorted by mu,
a branch whose bound cannot beat the best found is cut, and so is every later sibling. The last camera
is scored for all its remaining actions at once (packed bits, popcount).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from scene.conflict import conflict_limit
from scene.evaluation import Placement
from scene.problem import Problem

MAX_CAMERAS = 3


@dataclass(frozen=True)
class ThesisSolution:
    placements: list[Placement]
    value: float
    seconds: float
    evaluated: int
    """Tuples scored (branch-and-bound)."""
    enumeration: int
    """Tuples plain enumeration would score."""


@dataclass
class _Camera:
    id: str
    weight: float
    radius: float
    positions: np.ndarray  # (A, 3), sorted by mu descending
    mu: np.ndarray  # (A,)
    visible: np.ndarray  # (A, ceil(V/8)) uint8
    actions: np.ndarray  # original action ids, in sorted order
    symmetric_with_previous: bool


def _cameras(problem: Problem) -> list[_Camera]:
    beta = problem.scenario.utility.beta
    cameras, previous = [], None
    for camera in problem.scenario.cameras:
        table = problem.features(camera.entry)
        mu = table.local_utility(beta).reshape(-1)
        order = np.argsort(-mu, kind="stable")
        visible = table.visible.reshape(table.n_candidates * table.n_targets, -1)
        symmetric = previous is not None and previous.entry == camera.entry and previous.weight == camera.weight
        cameras.append(_Camera(camera.id, camera.weight, camera.body_radius,
                               np.repeat(table.positions, table.n_targets, axis=0)[order], mu[order],
                               visible[order], order, symmetric))
        previous = camera
    return cameras


def _popcount(bits: np.ndarray) -> np.ndarray:
    return np.bitwise_count(bits).sum(axis=-1).astype(np.int64)


class _Search:
    def __init__(self, problem: Problem, cameras: list[_Camera]):
        spec = problem.scenario.utility
        self.cameras, self.spec = cameras, spec
        self.penalty = spec.gamma * 100.0 / problem.scene.targets.n_vertices
        self.tail_bound = [sum(c.weight * c.mu[0] for c in cameras[k:]) for k in range(len(cameras) + 1)]
        self.best_value, self.best = -math.inf, None
        self.evaluated = 0

    def _clear(self, camera: _Camera, chosen: list[tuple[int, int]]) -> np.ndarray:
        ok = np.ones(len(camera.mu), dtype=bool)
        for k, index in chosen:
            other = self.cameras[k]
            distance = np.linalg.norm(camera.positions - other.positions[index], axis=1)
            ok &= distance >= conflict_limit(self.spec.min_separation, camera.radius, other.radius)
        return ok

    def _score_last(self, chosen: list[tuple[int, int]], partial_mu: float) -> None:
        level = len(chosen)
        camera = self.cameras[level]
        ok = self._clear(camera, chosen)
        if camera.symmetric_with_previous and chosen:
            ok[: chosen[-1][1] + 1] = False  # unordered tuples of interchangeable cameras
        if not ok.any():
            return
        candidates = np.flatnonzero(ok & (partial_mu + camera.weight * camera.mu > self.best_value))
        if len(candidates) == 0:
            return
        self.evaluated += len(candidates)
        sets = [self.cameras[k].visible[i] for k, i in chosen]
        union = np.bitwise_or.reduce(sets, axis=0) if sets else np.zeros_like(camera.visible[0])
        new = camera.visible[candidates]
        overlap = camera.weight * _popcount(new & union)
        for position, (k, _) in enumerate(chosen):
            mine = sets[position]
            others = [s for j, s in enumerate(sets) if j != position]
            shared = np.bitwise_or.reduce(others, axis=0) if others else np.zeros_like(mine)
            base = _popcount(mine & shared)
            overlap = overlap + self.cameras[k].weight * (base + _popcount(new & (mine & ~shared)))
        values = partial_mu + camera.weight * camera.mu[candidates] - self.penalty * overlap
        top = int(np.argmax(values))
        if values[top] > self.best_value:
            self.best_value, self.best = float(values[top]), chosen + [(level, int(candidates[top]))]

    def search(self, chosen: list[tuple[int, int]], partial_mu: float) -> None:
        level = len(chosen)
        if level == len(self.cameras) - 1:
            self._score_last(chosen, partial_mu)
            return
        camera = self.cameras[level]
        ok = self._clear(camera, chosen)
        start = chosen[-1][1] + 1 if camera.symmetric_with_previous and chosen else 0
        for index in range(start, len(camera.mu)):
            bound = partial_mu + camera.weight * camera.mu[index] + self.tail_bound[level + 1]
            if bound <= self.best_value:
                break  # sorted by mu: no later sibling can do better
            if ok[index]:
                self.search(chosen + [(level, index)], partial_mu + camera.weight * camera.mu[index])


def solve_thesis(problem: Problem) -> ThesisSolution:
    cameras = _cameras(problem)
    if not 1 <= len(cameras) <= MAX_CAMERAS:
        raise ValueError(f"the exhaustive thesis optimum takes 1 to {MAX_CAMERAS} cameras, not {len(cameras)}")
    started = time.perf_counter()
    search = _Search(problem, cameras)
    search.search([], 0.0)
    names = problem.scene.targets.names
    placements = []
    for k, index in search.best:
        camera = cameras[k]
        action = int(camera.actions[index])
        placements.append(Placement(camera.id, tuple(map(float, camera.positions[index])), names[action % len(names)]))
    enumeration = math.prod(len(c.mu) for c in cameras)
    return ThesisSolution(placements, search.best_value, time.perf_counter() - started, search.evaluated, enumeration)


def enumerate_pairs(problem: Problem) -> tuple[float, float]:
    """Plain enumeration for two cameras of one entry: every pair scored at once (matrix products).

    Returns (best value, seconds); the baseline the branch-and-bound is measured against.
    """
    cameras = problem.scenario.cameras
    if len(cameras) != 2 or cameras[0].entry != cameras[1].entry:
        raise ValueError("plain pair enumeration takes exactly two cameras of one entry")
    started = time.perf_counter()
    spec, table = problem.scenario.utility, problem.features(cameras[0].entry)
    mu = table.local_utility(spec.beta).reshape(-1)
    visible = np.unpackbits(table.visible.reshape(len(mu), -1), axis=1, count=table.n_vertices).astype(np.float32)
    shared = visible @ visible.T  # |v_a & v_b|, which both cameras count once each
    weight = cameras[0].weight
    value = weight * (mu[:, None] + mu[None, :] - 2 * spec.gamma * 100.0 * shared / table.n_vertices)
    positions = np.repeat(table.positions, table.n_targets, axis=0)
    distance = np.linalg.norm(positions[:, None] - positions[None], axis=2)
    radius = problem.model_of(cameras[0]).body_radius
    value[distance < conflict_limit(spec.min_separation, radius, radius)] = -np.inf
    return float(value.max()), time.perf_counter() - started
