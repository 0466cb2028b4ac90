"""A coverage instance: per camera entry, candidate positions and the facets each action inspects.

Scene-independent, so that the exact optimum, the greedy baseline and brute force can be compared on
small random instances as well as on bundled scenarios.
"""
from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

from planning.errors import NoArrangement
from scene.conflict import conflict_limit, near_box
from scene.errors import InputError
from scene.evaluation import Placement
from scene.inspected_rows import InspectedRows
from scene.problem import Problem


@dataclass(frozen=True)
class Instance:
    """What the MILP needs, independent of scenes: per entry, candidate positions and inspected sets.

    positions[e] : (C_e, 3) float; inspected[e] : (C_e * T, F) bool, a scipy CSR matrix (action c * T + t;
    given dense, it is made one): a plant's actions each inspect a few facets of a floor's, and its dense
    matrices took 7.4 GB at 256 cameras; radius[e], count[e]: body radius and number of cameras;
    areas : (F,) float, what covering each facet is worth: its area times its target's weight (SPEC 4.4
    and ``scene.weights``), square metres; shares below are of their sum.
    """

    positions: list[np.ndarray]
    inspected: list[csr_matrix]
    radius: list[float]
    count: list[int]
    areas: np.ndarray
    n_targets: int
    min_separation: float

    def __post_init__(self) -> None:
        matrices = [csr_matrix(m, dtype=bool) for m in self.inspected]
        for matrix in matrices:
            matrix.eliminate_zeros()
            matrix.sort_indices()  # one form for one set of rows: the relaxation's cache key hashes it
        object.__setattr__(self, "inspected", matrices)

    def dense_bytes(self) -> int:
        """What the dense action x facet matrix of all entries would take (the MILP builds it)."""
        return sum(m.shape[0] for m in self.inspected) * len(self.areas)


def rows_matrix(rows: InspectedRows) -> csr_matrix:
    """(A, F) bool CSR of an entry's inspected rows."""
    return csr_matrix((np.ones(len(rows.facets), dtype=bool), rows.facets, rows.offsets),
                      shape=(rows.n_actions, rows.n_faces))


def instance_of(problem: Problem) -> Instance:
    entries = sorted(problem.models)
    counts = Counter(c.entry for c in problem.scenario.cameras)  # one pass, not one an entry (25 M at 10,000)
    return Instance(
        positions=[problem.models[e].candidates for e in entries],
        inspected=[rows_matrix(problem.inspected_rows(e)) for e in entries],
        radius=[problem.models[e].body_radius for e in entries],
        count=[counts[e] for e in entries],
        areas=problem.scene.targets.face_values,
        n_targets=len(problem.scene.targets.names),
        min_separation=problem.scenario.utility.min_separation,
    )


def conflicting_pairs(instance: Instance, nodes: np.ndarray | None = None) -> np.ndarray:
    """(k, 2) int, increasing: pairs of candidate nodes (global ids over all entries; of ``nodes`` only, if
    given) that conflict."""
    positions = np.concatenate(instance.positions)
    entry = np.concatenate([np.full(len(p), e) for e, p in enumerate(instance.positions)])
    nodes = np.arange(len(positions)) if nodes is None else np.asarray(nodes, dtype=np.int64)
    radius = np.asarray(instance.radius)[entry]
    reach = float(conflict_limit(instance.min_separation, max(instance.radius), max(instance.radius)))
    found = cKDTree(positions[nodes]).query_pairs(reach, output_type="ndarray").astype(np.int64).reshape(-1, 2)
    pairs = nodes[found[np.lexsort((found[:, 1], found[:, 0]))]]  # i < j within a pair, as query_pairs gives
    if len(pairs) == 0:
        return pairs
    distance = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    limit = conflict_limit(instance.min_separation, radius[pairs[:, 0]], radius[pairs[:, 1]])
    return pairs[distance < limit]


def greedy_actions(instance: Instance) -> list[list[int]]:
    """Sequential greedy: camera by camera (entries in order), the clear action of largest marginal area;
    ties go to the lowest action id."""
    T = instance.n_targets
    free = instance.areas.copy()  # what covering each facet is still worth
    taken, taken_radius, n_taken = np.empty((sum(instance.count), 3)), np.empty(sum(instance.count)), 0
    chosen: list[list[int]] = []
    for e, count in enumerate(instance.count):
        candidates = instance.positions[e]
        mine = []
        for _ in range(count):
            # a position's, whatever the target; and only the cameras placed near this entry's candidates
            # can conflict with one (each camera against every one placed, on every action: days at 4,096)
            ok = np.ones(len(candidates), dtype=bool)
            limit = conflict_limit(instance.min_separation, instance.radius[e], taken_radius[:n_taken])
            for k in np.flatnonzero(near_box(candidates, taken[:n_taken], limit)):
                ok &= np.linalg.norm(candidates - taken[k], axis=1) >= limit[k]
            if not ok.any():
                break
            # the worth left kept up to date, not made anew from the whole floor's facets for each camera
            gain = np.where(np.repeat(ok, T), instance.inspected[e] @ free, -np.inf)
            best = int(np.argmax(gain))
            free[instance.inspected[e][best].indices] = 0.0
            taken[n_taken], taken_radius[n_taken] = candidates[best // T], instance.radius[e]
            n_taken += 1
            mine.append(best)
        chosen.append(sorted(mine))
    return chosen


def complete(instance: Instance, actions: list[list[int]], method: str) -> list[list[int]]:
    """``actions`` if they place every camera of every entry, else NoArrangement saying how many fit."""
    placed, wanted = sum(map(len, actions)), sum(instance.count)
    if placed < wanted:
        raise NoArrangement(f"{method} placed {placed} of {wanted} cameras: every candidate left for the others "
                            "conflicts with a camera placed (fewer cameras, or a smaller min_separation)")
    return actions


def covered_by(instance: Instance, actions: list[list[int]]) -> np.ndarray:
    """(F,) bool: the facets some of ``actions`` (per entry, action ids) inspects."""
    covered = np.zeros(len(instance.areas), dtype=bool)
    for e, ids in enumerate(actions):
        for action in ids:
            covered[instance.inspected[e][action].indices] = True
    return covered


def covered_share(instance: Instance, actions: list[list[int]]) -> float:
    covered = covered_by(instance, actions)
    return float(instance.areas[covered].sum() / instance.areas.sum())


def placements_of(problem: Problem, actions: list[list[int]]) -> list[Placement]:
    """Assign the chosen actions of each entry (ids c * T + t) to its cameras, in camera order."""
    targets = problem.scene.targets
    T = len(targets.names)
    placements, cameras_of = [], {}
    for camera in problem.scenario.cameras:
        cameras_of.setdefault(camera.entry, []).append(camera)
    for e, entry in enumerate(sorted(problem.models)):
        candidates = problem.models[entry].candidates
        for camera, action in zip(cameras_of.get(entry, []), actions[e]):
            c, t = divmod(action, T)
            placements.append(Placement(camera.id, tuple(map(float, candidates[c])), targets.names[t]))
    return placements


def actions_of(problem: Problem, agents: list[dict]) -> list[list[int]]:
    """The inverse of :func:`placements_of`: per entry, the action ids of cameras given as result.json's
    ``agents`` (id, position, target); raises ValueError naming a camera that is not at a candidate of
    its entry or looks at no target of the scene (a run of another scenario)."""
    targets = problem.scene.targets
    entries = sorted(problem.models)
    index_of = {entry: e for e, entry in enumerate(entries)}
    entry_of = {camera.id: index_of[camera.entry] for camera in problem.scenario.cameras}
    actions: list[list[int]] = [[] for _ in entries]
    for agent in agents:
        if agent.get("position") is None or agent["id"] not in entry_of:
            continue  # a camera that failed, or one this scenario does not have
        e = entry_of[agent["id"]]
        candidates = problem.models[entries[e]].candidates
        distance = np.linalg.norm(candidates - np.asarray(agent["position"], dtype=np.float64), axis=1)
        c = int(np.argmin(distance))
        if distance[c] > 1e-6 or agent.get("target") not in targets.index_of:
            raise ValueError(f"camera {agent['id']} at {agent['position']} looking at {agent.get('target')} is no "
                             "action of this scenario")
        actions[e].append(c * len(targets.names) + targets.target_index(agent["target"]))
    return [sorted(ids) for ids in actions]


def actions_in_file(problem: Problem, path: str | Path, field: str = "--start") -> list[list[int]]:
    """The arrangement of a result file (of vantage run, greedy or optimum) as per-entry action ids;
    raises InputError naming ``field`` for a file that cannot be read or holds no arrangement of this
    scenario."""
    try:
        return actions_of(problem, json.loads(Path(path).read_text())["agents"])
    except OSError as error:
        raise InputError(path, field, f"cannot read: {error.strerror}") from None
    except (ValueError, KeyError, TypeError) as error:
        raise InputError(path, field, f"not an arrangement of this scenario: {error}") from None
