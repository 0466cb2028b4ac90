"""Choosing the next look (seed 6.3, eq 8) and the next position (section 7), for three strategies.

- greedy: the look maximising E(f) = P(f) / t(f); move when the best P(f) falls below the threshold, to
  the reachable floor position whose expected sensed sphere holds the most probability;
- non-planning: the looks in a fixed order (angle size by angle size, then band by band, pan
  increasing), ignoring the distribution; move to the nearest unvisited reachable position when done;
- random: a uniformly random unused look; move to a random unvisited reachable position when done.
"""
from __future__ import annotations

import math

import numpy as np

from search.actions import ActionTable
from search.belief import Belief
from scene.search_spec import Costs


def turn_angle(from_axis: np.ndarray, to_axes: np.ndarray) -> np.ndarray:
    """(k,) float, radians: the rotation of the viewing axis from ``from_axis`` (3,) to each of ``to_axes`` (k, 3)."""
    return np.arccos(np.clip(to_axes @ from_axis, -1.0, 1.0))


def look_costs(costs: Costs, axis: np.ndarray, to_axes: np.ndarray) -> np.ndarray:
    """(k,) float, seconds: t(f) of looks along ``to_axes`` (k, 3) from the current viewing ``axis`` (3,)."""
    return costs.look_s + costs.pan_tilt_s_per_rad * turn_angle(axis, to_axes)


def look_cost(costs: Costs, axis: np.ndarray, look) -> float:
    """t(f) of one ``look`` (a :class:`~search.actions.Look`) from the current viewing ``axis``."""
    return float(look_costs(costs, axis, look.axis()[None])[0])


def detection_probabilities(belief: Belief, table: ActionTable) -> np.ndarray:
    """(L,) float: P(f) of eq 3 for each look of the table under ``belief``."""
    return np.array([belief.detection_probability(cubes, b) for cubes, b in zip(table.cubes, table.b)])


def choose_look(strategy: str, belief: Belief, table: ActionTable, used: set[int], axis: np.ndarray,
                costs: Costs, move_threshold: float, rng: np.random.Generator) -> int | None:
    """The next look's index in ``table``, or None to move on. Looks already taken here are never
    repeated (the seed, section 4: a failed look fails again)."""
    open_ = np.array([k not in used and len(table.cubes[k]) > 0 for k in range(len(table.looks))], dtype=bool)
    if not open_.any():
        return None
    if strategy == "non-planning":
        return int(np.flatnonzero(open_)[0])
    if strategy == "random":
        return int(rng.choice(np.flatnonzero(open_)))
    probability = np.where(open_, detection_probabilities(belief, table), -1.0)
    if probability.max() < move_threshold or probability.max() <= 0:
        return None
    value = np.where(open_, probability / look_costs(costs, axis, table.axes), -np.inf)
    return int(np.argmax(value))  # ties: the first in table order


def floor_positions(low: np.ndarray, high: np.ndarray, grid: float) -> np.ndarray:
    """(k, 2) float: centres of the floor squares of side ``grid`` (the candidate positions, section 7)."""
    counts = np.maximum(np.floor((high[:2] - low[:2]) / grid).astype(int), 1)
    step = (high[:2] - low[:2]) / counts
    ix, iy = np.meshgrid(np.arange(counts[0]), np.arange(counts[1]), indexing="ij")
    return low[:2] + (np.stack([ix.ravel(), iy.ravel()], axis=1) + 0.5) * step


def choose_position(strategy: str, here: np.ndarray, candidates: np.ndarray, reachable: np.ndarray,
                    visited: list[np.ndarray], expected: np.ndarray | None, rng: np.random.Generator) -> int | None:
    """Index of the next floor position among ``candidates`` (k, 2), or None when there is none.

    reachable : (k,) bool, a straight open path leads there
    expected : (k,) float, probability in each candidate's expected sensed sphere (greedy only)
    """
    fresh = reachable & np.array([all(np.linalg.norm(c - v) > 1e-9 for v in visited) for c in candidates], dtype=bool)
    if not fresh.any():
        return None
    distance = np.linalg.norm(candidates - here, axis=1)
    if strategy == "greedy":
        score = np.where(fresh, expected, -np.inf)
        best = np.flatnonzero(score >= score.max() - 1e-15)
        return int(best[np.argmin(distance[best])]) if math.isfinite(score.max()) and score.max() > 0 else None
    if strategy == "random":
        return int(rng.choice(np.flatnonzero(fresh)))
    return int(np.argmin(np.where(fresh, distance, np.inf)))
