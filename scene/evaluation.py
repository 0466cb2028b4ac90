"""Evaluate a placement: utilities and coverage of given camera positions (``vantage evaluate``)."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from scene.candidates import feasible_mask
from scene.errors import InputError
from scene.problem import Problem
from scene.fields import Point3
from scene.scenario import Scenario, first_problem
from scene.ragged import union_mask
from scene.types import BoolArray
from scene.utility import adjusted_utility, coverage, local_utility, shared_counts, weighted_share


@dataclass(frozen=True)
class Placement:
    """One camera's pose: its id, position (metres) and the target it looks at."""

    camera_id: str
    position: tuple[float, float, float]
    target: str


class _AgentEntry(BaseModel):
    model_config = ConfigDict(extra="ignore")
    id: str
    position: Point3 | None = None  # absent for a camera that failed: it has no pose
    target: str | None = None


class _RunRecord(BaseModel):
    model_config = ConfigDict(extra="ignore")
    scenario_file: str
    agents_override: int | None = None


class _ResultFile(BaseModel):
    model_config = ConfigDict(extra="ignore")
    agents: list[_AgentEntry]
    seed: int | None = None
    utility_mode: str | None = None
    run: _RunRecord | None = None


def _read_result(path: str | Path) -> _ResultFile:
    try:
        return _ResultFile.model_validate(json.loads(Path(path).read_text(encoding="utf-8")))
    except FileNotFoundError:
        raise InputError(path, "(file)", "no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InputError(path, "(file)", f"not a readable JSON file: {error}") from None
    except ValidationError as error:
        raise InputError(path, *first_problem(error)) from None


def read_placements(path: str | Path, scenario: Scenario, target_names: tuple[str, ...]) -> list[Placement]:
    """The ``agents[].id/position/target`` of a result file, checked against the scenario and its targets;
    a camera without a position (it failed) is left out."""
    result = _read_result(path)
    ids = {camera.id for camera in scenario.cameras}
    placements = []
    for index, agent in enumerate(result.agents):
        if agent.id not in ids:
            raise InputError(path, f"agents[{index}].id", f"no camera {agent.id!r} in {scenario.path}")
        if agent.position is None:
            continue
        if agent.target not in target_names:
            raise InputError(path, f"agents[{index}].target", f"no target {agent.target!r} in the scene")
        placements.append(Placement(agent.id, agent.position, agent.target))
    return placements


def run_settings(path: str | Path) -> dict:
    """The scenario file, agent count, seed and utility mode a ``vantage run`` result records
    (``load_scenario``'s keywords and the path); exit 2 naming the field when it records none."""
    result = _read_result(path)
    if result.run is None:
        raise InputError(path, "run.scenario_file", "missing: not a vantage run result; name the scenario")
    return {"path": result.run.scenario_file, "agents": result.run.agents_override, "seed": result.seed,
            "mode": result.utility_mode}


REVISION_KEYS = frozenset({"revision", "scene_revision", "events", "converged", "invariants", "coverage", "messages"})


def revisions_beside(trace: str | Path) -> list[dict]:
    """A living session's arrangements, from the result.json beside ``trace`` (its ``revisions``, those
    that hold what a table of them needs); none if there is no such file or list."""
    try:
        revisions = json.loads(Path(trace).with_name("result.json").read_text()).get("revisions", [])
    except (OSError, ValueError, AttributeError):
        return []
    if not isinstance(revisions, list):
        return []
    return [r for r in revisions if isinstance(r, dict) and REVISION_KEYS <= set(r)]


def evaluate(problem: Problem, placements: list[Placement]) -> dict:
    """Per-camera utility, adjusted utility (P_c = 0: it depends on history), global utility, coverage."""
    targets = problem.scene.targets
    utility_spec = problem.scenario.utility
    rows = _rows(problem, placements)
    visible = [row[1] for row in rows]
    inspected = [row[2] for row in rows]
    shared = shared_counts(visible, targets.n_vertices)
    feasible = _feasible(problem, placements)
    agents, global_thesis = [], 0.0
    for (camera, _, _, counts), shared_k, placement, ok in zip(rows, shared, placements, feasible):
        mu = float(local_utility(counts, targets, utility_spec.beta))
        mu_adj = float(adjusted_utility(mu, int(shared_k), targets, utility_spec.gamma, 0.0))
        global_thesis += camera.weight * mu_adj
        agents.append({
            "id": camera.id, "position": list(map(float, placement.position)), "target": placement.target,
            "look_at": targets.centroids[targets.target_index(placement.target)].tolist(), "utility": round(mu, 6), "adjusted_utility": round(mu_adj, 6),
            "feasible": bool(ok),
        })
    union = union_mask(inspected, targets.n_faces)
    cover = coverage(targets, union)
    report = {"scenario": problem.scenario.name, "utility_mode": utility_spec.mode, "agents": agents}
    if utility_spec.mode == "thesis":
        return report | {"global_utility": round(global_thesis, 6), "coverage": cover}
    if targets.unweighted:
        return report | {"global_utility": round(100.0 * cover["all"], 6), "coverage": cover}
    # weighted: 100 points are the whole target set's worth, what the certificate bounds too
    weighted = weighted_share(targets, union)
    return report | {"global_utility": round(100.0 * weighted, 6), "coverage": cover,
                     "weighted_coverage": weighted, "weights": targets.weight_of()}


def objective(report: dict) -> float:
    """What a report's arrangement reaches of what coverage mode maximises (its certificate's coverage):
    the weighted share of the target set if its targets are weighted, else the covered share of its area."""
    return report.get("weighted_coverage", report["coverage"]["all"])


def inspected_by(problem: Problem, placements: list[Placement]) -> BoolArray:
    """(n, F) bool: the target facets each of the n placements inspects."""
    rows = _rows(problem, placements)
    dense = np.zeros((len(rows), problem.scene.targets.n_faces), dtype=bool)
    for k, row in enumerate(rows):
        dense[k, row[2]] = True
    return dense


def inspected_union(problem: Problem, placements: list[Placement]) -> BoolArray:
    """(F,) bool: the facets at least one of the placements inspects."""
    return union_mask([row[2] for row in _rows(problem, placements)], problem.scene.targets.n_faces)


def _rows(problem: Problem, placements: list[Placement]) -> list[tuple]:
    """(camera, visible vertex ids, inspected facet ids, counts (5,) int) of each placement: its feature row
    at its position and target, as ids (dense rows of the whole target set were 0.6 MB a camera, 6 GB
    for a 10,000-camera plant, which the evaluation killed at 24 GB). The rows are computed one table per camera entry and target, for all its
    new places at once and for that aim only (at a 256-camera plant 512 one-row tables of every aim took
    9.8 of the 14 s from the last FINAL to result.json), and kept on the problem (each placement's own
    row: a 1,024-camera plant's whole table is 30 MB a place) for the next evaluation of the same places
    (the certificate's)."""
    targets = problem.scene.targets
    cameras = {camera.id: camera for camera in problem.scenario.cameras}
    for index, placement in enumerate(placements):
        if placement.target not in targets.names:
            raise ValueError(f"placement {index}: no target {placement.target!r} in the scene")
    keys = [(cameras[p.camera_id], (tuple(map(float, p.position)), targets.target_index(p.target))) for p in placements]
    new: dict[tuple[int, int], set] = {}
    for camera, (position, t) in keys:
        if (position, t) not in problem.placed.get(camera.entry, {}):
            new.setdefault((camera.entry, t), set()).add(position)
    for (entry, t), places in sorted(new.items()):
        positions = sorted(places)
        table = problem.features_at(problem.models[entry], np.asarray(positions, dtype=np.float64), aim=t)
        problem.placed.setdefault(entry, {}).update({
            (position, t): (np.flatnonzero(table.bits("visible", i, 0)).astype(np.int32),
                            np.flatnonzero(table.bits("inspected", i, 0)).astype(np.int32), table.counts[i, 0].copy())
            for i, position in enumerate(positions)})
    return [(camera, *problem.placed[camera.entry][key]) for camera, key in keys]


def _feasible(problem: Problem, placements: list[Placement]) -> BoolArray:
    """(n,) bool: each placement's body is clear of every object (one test per body radius: 256
    one-point tests took 2.9 s, most of it setting up each object's containment test)."""
    cameras = {camera.id: camera for camera in problem.scenario.cameras}
    radii = np.array([cameras[p.camera_id].body_radius for p in placements], dtype=np.float64)
    positions = np.asarray([p.position for p in placements], dtype=np.float64).reshape(-1, 3)
    ok = np.zeros(len(placements), dtype=bool)
    for radius in np.unique(radii):
        ok[radii == radius] = feasible_mask(problem.scene, problem.collisions, positions[radii == radius], float(radius))
    return ok
