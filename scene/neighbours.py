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
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, shortest_path
from scipy.spatial import cKDTree

from scene.conflict import conflict_limit
from scene.problem import Problem
from scene.ragged import union_mask


EXACT_DIAMETER_ENTRIES = 4096
"""Entry graphs up to this size get their exact diameter (a breadth-first search from every entry, in
scipy); larger ones twice the eccentricity of a central entry, an upper bound."""


@dataclass(frozen=True)
class NeighbourGraph:
    """neighbours[camera id] : the ids of its neighbours, sorted; diameter : an upper bound on the hops
    between any two cameras of one connected part (the local protocol's termination waits that long)."""

    neighbours: dict[str, tuple[str, ...]]
    diameter: int
    entries: dict[int, frozenset[int]]
    """For each camera entry, the entries whose cameras neighbour its cameras (itself included): what
    an agent needs to tell a camera it has not heard of yet (one started by hand) by its entry."""

    def degree(self) -> dict[str, float]:
        """result.json's ``neighbours`` block: min, median and max degree."""
        degrees = [len(n) for n in self.neighbours.values()] or [0]
        return {"min": int(min(degrees)), "median": float(np.median(degrees)), "max": int(max(degrees))}


def entry_reach(problem: Problem, entry: int) -> np.ndarray:
    """(F,) bool: the facets some action of camera entry ``entry`` inspects (its inspected rows: a plant's
    graph needs no full table)."""
    rows = problem.inspected_rows(entry)
    return union_mask([rows.facets], rows.n_faces)


def neighbour_entries(problem: Problem) -> dict[int, set[int]]:
    """For each camera entry, the entries whose cameras neighbour its cameras (itself included). The pairs
    come from a sparse product of the entries' reaches and one k-d tree of every candidate: a dense
    (entries x facets) product and a query a pair of entries took 8 GB and grew with the square of the
    floor (10,000 cameras: 2,500 entries, 375,000 facets)."""
    entries = sorted(problem.models)
    near = {e: {e} for e in entries}
    for i, j in _sharing(problem, entries) | _within_conflict(problem, entries):
        near[entries[i]].add(entries[j])
        near[entries[j]].add(entries[i])
    return near


def _sharing(problem: Problem, entries: list[int]) -> set[tuple[int, int]]:
    """(i, j), i < j, indices into ``entries``: some facet both entries' actions can inspect."""
    tables = [problem.inspected_rows(e) for e in entries]
    reached = [np.unique(table.facets) for table in tables]
    rows = np.repeat(np.arange(len(entries)), [len(facets) for facets in reached])
    columns = np.concatenate(reached) if reached else np.zeros(0, dtype=np.int64)
    reach = csr_matrix((np.ones(len(rows), dtype=np.int32), (rows, columns)),
                       shape=(len(entries), max((table.n_faces for table in tables), default=0)))
    shared = (reach @ reach.T).tocoo()
    return {(i, j) for i, j in zip(shared.row.tolist(), shared.col.tolist()) if i < j}


def _within_conflict(problem: Problem, entries: list[int]) -> set[tuple[int, int]]:
    """(i, j), i < j: a candidate of one entry closer to one of the other than the two's conflict
    distance (SPEC 3.6)."""
    candidates = [problem.models[e].candidates for e in entries]
    if not sum(len(c) for c in candidates):
        return set()
    owner = np.repeat(np.arange(len(entries)), [len(c) for c in candidates])
    points = np.concatenate(candidates)
    radii = np.array([problem.models[e].body_radius for e in entries])
    spec = problem.scenario.utility
    widest = float(conflict_limit(spec.min_separation, radii.max(), radii.max()))
    pairs = cKDTree(points).query_pairs(widest, output_type="ndarray")  # every pair within <= widest
    first, second = owner[pairs[:, 0]], owner[pairs[:, 1]]
    apart = np.linalg.norm(points[pairs[:, 0]] - points[pairs[:, 1]], axis=1)
    close = (first != second) & (apart < conflict_limit(spec.min_separation, radii[first], radii[second]))
    return {(min(i, j), max(i, j)) for i, j in zip(first[close].tolist(), second[close].tolist())}


def neighbour_graph(problem: Problem) -> NeighbourGraph:
    """Every camera's neighbours, by the definition above."""
    entries = neighbour_entries(problem)
    by_entry: dict[int, list[str]] = {}
    for camera in problem.scenario.cameras:
        by_entry.setdefault(camera.entry, []).append(camera.id)
    neighbours = {camera.id: tuple(sorted(peer for e in entries[camera.entry] for peer in by_entry.get(e, [])
                                          if peer != camera.id))
                  for camera in problem.scenario.cameras}
    manned = {e: near & set(by_entry) for e, near in entries.items() if e in by_entry}
    # two cameras of one entry are one hop apart; of two entries, as many as the entries are
    shared = any(len(ids) > 1 for ids in by_entry.values())
    return NeighbourGraph(neighbours, max(entry_diameter(manned), int(shared)),
                          {e: frozenset(near) for e, near in entries.items()})


def entry_diameter(entries: dict[int, set[int]]) -> int:
    """The diameter (hops) of the entry graph's largest connected part, or an upper bound past
    EXACT_DIAMETER_ENTRIES entries."""
    order = sorted(entries)
    index = {e: k for k, e in enumerate(order)}
    rows = [index[e] for e in order for f in entries[e] if f != e]
    columns = [index[f] for e in order for f in entries[e] if f != e]
    graph = csr_matrix((np.ones(len(rows)), (rows, columns)), shape=(len(order), len(order)))
    if len(order) <= EXACT_DIAMETER_ENTRIES:
        hops = shortest_path(graph, unweighted=True, directed=False)
        finite = hops[np.isfinite(hops)]
        return int(finite.max()) if len(finite) else 0
    return max(2 * _eccentricity(graph, _central(graph, part)) for part in _components(graph))


def _components(graph) -> list[np.ndarray]:
    count, labels = connected_components(graph, directed=False)
    return [np.flatnonzero(labels == k) for k in range(count)]


def _eccentricity(graph, node: int) -> int:
    hops = shortest_path(graph, unweighted=True, directed=False, indices=[node])[0]
    return int(hops[np.isfinite(hops)].max())


def _central(graph, part: np.ndarray) -> int:
    """A node near the middle of ``part``: halfway along a longest shortest path found by two sweeps."""
    first = int(part[0])
    hops = shortest_path(graph, unweighted=True, directed=False, indices=[first])[0]
    far = int(np.argmax(np.where(np.isfinite(hops), hops, -1)))
    hops, predecessors = shortest_path(graph, unweighted=True, directed=False, indices=[far], return_predecessors=True)
    end = int(np.argmax(np.where(np.isfinite(hops[0]), hops[0], -1)))
    path = [end]
    while path[-1] != far:
        path.append(int(predecessors[0][path[-1]]))
    return path[len(path) // 2]
