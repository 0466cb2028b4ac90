"""What must hold of a final arrangement before anyone calls it converged (SPEC 7, ``invariants``).

- No two final cameras conflict (SPEC 3.6: closer than ``min_separation``, or body spheres touching).
- Every final pose is a feasible candidate of its own camera entry (SPEC 3.1).
- Every reporting agent's last view of the others' final positions is what they report: an agent that
  dropped a live peer, or holds it somewhere else, negotiated against a team that did not exist.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from scene.conflict import conflict, conflict_limit
from scene.evaluation import Placement
from scene.problem import Problem

SAME_POSITION_M = 1e-9
"""Positions are candidate centres sent as JSON floats: equal ones agree to far better than this."""


def arrangement_violations(problem: Problem, placements: list[Placement]) -> list[str]:
    """Conflicting pairs and poses that are not candidates of their camera, one sentence each."""
    cameras = {camera.id: camera for camera in problem.scenario.cameras}
    spec = problem.scenario.utility
    violations = []
    for placement in placements:
        camera = cameras[placement.camera_id]
        candidates = problem.model_of(camera).candidates
        if np.min(np.linalg.norm(candidates - np.asarray(placement.position), axis=1)) > SAME_POSITION_M:
            violations.append(f"{camera.id} at {_rounded(placement.position)} is not a feasible candidate of "
                              f"cameras[{camera.entry}]")
    for k, j in _close_pairs(placements, [cameras[p.camera_id].body_radius for p in placements], spec.min_separation):
        first, second = placements[k], placements[j]
        a, b = cameras[first.camera_id], cameras[second.camera_id]
        if conflict(first.position, second.position, a.body_radius, b.body_radius, spec.min_separation):
            distance = float(np.linalg.norm(np.subtract(first.position, second.position)))
            violations.append(f"{a.id} and {b.id} conflict: {distance:.3f} m apart (min_separation "
                              f"{spec.min_separation} m, body radii {a.body_radius} + {b.body_radius} m)")
    return violations


def _close_pairs(placements: list[Placement], radii: list[float], min_separation: float) -> list[tuple[int, int]]:
    """(k, j), k < j, in that order: the pairs of placements near enough that they may conflict (within
    the largest conflict distance, and a little more against rounding), of all N^2 / 2 (a pass over
    every pair of a 10,000-camera arrangement was minutes)."""
    if len(placements) < 2:
        return []
    limit = conflict_limit(min_separation, max(radii), max(radii))
    tree = cKDTree(np.array([p.position for p in placements], dtype=np.float64))
    return sorted(tree.query_pairs(limit * (1.0 + 1e-9) + 1e-12))


def agreement_violations(views: dict[str, dict[str, list[float] | None]],
                         positions: dict[str, tuple[float, float, float]],
                         neighbours: dict[str, tuple[str, ...]] | None = None) -> list[str]:
    """``views``: each reporting agent's last known position of each peer (None: it dropped the peer);
    ``positions``: the final position each camera reports; ``neighbours``: under the local protocol,
    whom each agent negotiates with (it holds no view of anyone else)."""
    violations = []
    for agent, view in sorted(views.items()):
        # its neighbours only, not every camera for each agent (10,000 x 10,000 at a plant floor)
        peers = sorted(positions) if neighbours is None else sorted(set(neighbours.get(agent, ())) & positions.keys())
        for peer in peers:
            if peer == agent:
                continue
            position, seen = positions[peer], view.get(peer)
            if seen is None:
                violations.append(f"{agent} ended without {peer} (it dropped {peer}, which ended at "
                                  f"{_rounded(position)})")
            elif np.linalg.norm(np.subtract(seen, position)) > SAME_POSITION_M:
                violations.append(f"{agent} holds {peer} at {_rounded(seen)}, but {peer} ended at {_rounded(position)}")
    return violations


def invariants(violations: list[str]) -> dict:
    """result.json's ``invariants`` block."""
    return {"ok": not violations, "violations": violations}


def _rounded(position) -> list[float]:
    return [round(float(v), 4) for v in position]
