"""What must hold of a final arrangement before anyone calls it converged (SPEC 7, ``invariants``).

- No two final cameras conflict (SPEC 3.6: closer than ``min_separation``, or body spheres touching).
- Every final pose is a feasible candidate of its own camera entry (SPEC 3.1).
- Every reporting agent's last view of the others' final positions is what they report: an agent that
  dropped a live peer, or holds it somewhere else, negotiated against a team that did not exist.
"""
from __future__ import annotations

import numpy as np

from scene.conflict import conflict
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
    for k, first in enumerate(placements):
        for second in placements[k + 1:]:
            a, b = cameras[first.camera_id], cameras[second.camera_id]
            if conflict(first.position, second.position, a.body_radius, b.body_radius, spec.min_separation):
                distance = float(np.linalg.norm(np.subtract(first.position, second.position)))
                violations.append(f"{a.id} and {b.id} conflict: {distance:.3f} m apart (min_separation "
                                  f"{spec.min_separation} m, body radii {a.body_radius} + {b.body_radius} m)")
    return violations


def agreement_violations(views: dict[str, dict[str, list[float] | None]],
                         positions: dict[str, tuple[float, float, float]],
                         neighbours: dict[str, tuple[str, ...]] | None = None) -> list[str]:
    """``views``: each reporting agent's last known position of each peer (None: it dropped the peer);
    ``positions``: the final position each camera reports; ``neighbours``: under the local protocol,
    whom each agent negotiates with (it holds no view of anyone else)."""
    violations = []
    for agent, view in sorted(views.items()):
        for peer, position in sorted(positions.items()):
            if peer == agent or (neighbours is not None and peer not in neighbours.get(agent, ())):
                continue
            seen = view.get(peer)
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
