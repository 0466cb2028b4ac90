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
from scene.types import BoolArray
from scene.utility import adjusted_utility, coverage, local_utility, shared_counts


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


def evaluate(problem: Problem, placements: list[Placement]) -> dict:
    """Per-camera utility, adjusted utility (P_c = 0: it depends on history), global utility, coverage."""
    targets = problem.scene.targets
    utility_spec = problem.scenario.utility
    rows = _rows(problem, placements)
    visible = [table.bits("visible", 0, t) for _, _, table, t in rows]
    inspected = [table.bits("inspected", 0, t) for _, _, table, t in rows]
    rows = [(camera, model, table.counts[0, t], t) for camera, model, table, t in rows]
    shared = shared_counts(np.array(visible)) if visible else np.zeros(0, dtype=int)
    agents, global_thesis = [], 0.0
    for (camera, model, counts, t), shared_k, placement in zip(rows, shared, placements):
        mu = float(local_utility(counts, targets, utility_spec.beta))
        mu_adj = float(adjusted_utility(mu, int(shared_k), targets, utility_spec.gamma, 0.0))
        global_thesis += camera.weight * mu_adj
        agents.append({
            "id": camera.id, "position": list(map(float, placement.position)), "target": placement.target,
            "look_at": targets.centroids[t].tolist(), "utility": round(mu, 6), "adjusted_utility": round(mu_adj, 6),
            "feasible": _feasible(problem, camera.body_radius, placement.position),
        })
    union = np.any(inspected, axis=0) if inspected else np.zeros(targets.n_faces, dtype=bool)
    cover = coverage(targets, union)
    global_utility = global_thesis if utility_spec.mode == "thesis" else 100.0 * cover["all"]
    return {"scenario": problem.scenario.name, "utility_mode": utility_spec.mode, "agents": agents,
            "global_utility": round(global_utility, 6), "coverage": cover}


def inspected_by(problem: Problem, placements: list[Placement]) -> BoolArray:
    """(n, F) bool: the target facets each of the n placements inspects."""
    rows = [table.bits("inspected", 0, t) for _, _, table, t in _rows(problem, placements)]
    return np.array(rows, dtype=bool).reshape(len(rows), problem.scene.targets.n_faces)


def inspected_union(problem: Problem, placements: list[Placement]) -> BoolArray:
    """(F,) bool: the facets at least one of the placements inspects."""
    return inspected_by(problem, placements).any(axis=0)


def _rows(problem: Problem, placements: list[Placement]) -> list[tuple]:
    """(camera, its model, the one-row feature table at its position, target index) per placement."""
    targets = problem.scene.targets
    cameras = {camera.id: camera for camera in problem.scenario.cameras}
    rows = []
    for index, placement in enumerate(placements):
        if placement.target not in targets.names:
            raise ValueError(f"placement {index}: no target {placement.target!r} in the scene")
        camera = cameras[placement.camera_id]
        model = problem.model_of(camera)
        table = problem.features_at(model, np.asarray([placement.position], dtype=np.float64))
        rows.append((camera, model, table, targets.target_index(placement.target)))
    return rows


def _feasible(problem: Problem, body_radius: float, position) -> bool:
    return bool(feasible_mask(problem.scene, problem.collisions, np.asarray([position], dtype=np.float64), body_radius)[0])
