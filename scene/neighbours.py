"""Which cameras can affect each other (SPEC 6a; docs/protocol.md, "Neighbours").

Two cameras are neighbours when some candidate action of one and some of the other inspect a common
facet, or when some candidate of one and some of the other are closer than the conflict distance
(SPEC 3.6): only then can one camera's choice change the other's gain or feasibility. Cameras of one
entry share candidates, so they are always neighbours; everything else is decided per pair of entries,
exactly, from the feature tables (each entry's reach, the facets any of its actions inspects) and the
candidate sets (a k-d tree, nearest candidate within the conflict distance).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from scene.conflict import conflict_limit
from scene.problem import Problem


@dataclass(frozen=True)
class NeighbourGraph:
    """neighbours[camera id] : the ids of its neighbours, sorted."""

    neighbours: dict[str, tuple[str, ...]]

    def degree(self) -> dict[str, float]:
        """result.json's ``neighbours`` block: min, median and max degree."""
        degrees = [len(n) for n in self.neighbours.values()] or [0]
        return {"min": int(min(degrees)), "median": float(np.median(degrees)), "max": int(max(degrees))}


def entry_reach(problem: Problem, entry: int) -> np.ndarray:
    """(F,) bool: the facets some action of camera entry ``entry`` inspects."""
    table = problem.features(entry)
    packed = np.bitwise_or.reduce(table.inspected.reshape(-1, table.inspected.shape[-1]), axis=0)
    return np.unpackbits(packed, count=table.n_faces).astype(bool)


def neighbour_entries(problem: Problem) -> dict[int, set[int]]:
    """For each camera entry, the entries whose cameras neighbour its cameras (itself included)."""
    entries = sorted(problem.models)
    reach = np.array([entry_reach(problem, e) for e in entries]).astype(np.float64)
    shared = (reach @ reach.T) > 0  # (E, E): some facet both can inspect
    trees = {e: cKDTree(problem.models[e].candidates) for e in entries}
    spec = problem.scenario.utility
    near = {e: {e} for e in entries}
    for i, first in enumerate(entries):
        for j in range(i + 1, len(entries)):
            second = entries[j]
            limit = float(conflict_limit(spec.min_separation, problem.models[first].body_radius,
                                         problem.models[second].body_radius))
            closest, _ = trees[second].query(problem.models[first].candidates, k=1)
            if shared[i, j] or (len(closest) and float(np.min(closest)) < limit):
                near[first].add(second)
                near[second].add(first)
    return near


def neighbour_graph(problem: Problem) -> NeighbourGraph:
    """Every camera's neighbours, by the definition above."""
    entries = neighbour_entries(problem)
    by_entry: dict[int, list[str]] = {}
    for camera in problem.scenario.cameras:
        by_entry.setdefault(camera.entry, []).append(camera.id)
    return NeighbourGraph({camera.id: tuple(sorted(peer for e in entries[camera.entry] for peer in by_entry.get(e, [])
                                                   if peer != camera.id))
                           for camera in problem.scenario.cameras})
