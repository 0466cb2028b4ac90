"""Neighbours (scene/neighbours.py, SPEC 6a): cameras that can inspect a common facet, or come within the
conflict distance of each other; nobody else."""
from __future__ import annotations

import sys
from types import SimpleNamespace

import numpy as np

from conftest import ROOT
from scene.inspected_rows import InspectedRows
from scene.neighbours import entry_reach, neighbour_entries, neighbour_graph
from scene.problem import build_problem
from scene.scenario import load_scenario

sys.path.insert(0, str(ROOT / "scenarios"))
from generate import write_plant  # noqa: E402


def test_a_row_of_cells_is_a_chain_of_neighbourhoods(tmp_path):
    """A row of four work cells 5.5 m apart, one camera each: a camera's depth of field ends ~5 m out, so
    each inspects its own part and the next cells' parts at most. Cells 1 and 2 share parts, so do 1 and
    3 (the part of cell 2 lies between them); cells 1 and 4, 16.5 m apart, have none in common."""
    (tmp_path / "scenes").mkdir()
    name = write_plant(tmp_path, tmp_path / "scenes", 1, 4, per_cell=1, voxel=1.0)
    problem = build_problem(load_scenario(tmp_path / f"{name}.yaml"))
    targets = problem.scene.targets
    reached = [{targets.names[t] for t in np.unique(targets.face_target[entry_reach(problem, e)])} for e in range(4)]
    assert "Target1" in reached[0] and "Target4" not in reached[0] and "Target1" not in reached[3]
    graph = neighbour_graph(problem)
    cells = {f"cell{k}-cam-1": k for k in range(1, 5)}
    assert graph.neighbours == {a: tuple(sorted(b for b in cells if b != a and abs(cells[a] - cells[b]) <= 2))
                                for a in cells}
    assert graph.degree() == {"min": 2, "median": 2.5, "max": 3}


def _stub(reach: list[list[bool]], candidates: list[list[list[float]]], min_separation: float):
    """A problem of one camera per entry: entry e's one action inspects ``reach[e]``, its candidates are
    ``candidates[e]`` (radius 0.05 m)."""
    def inspected_rows(entry):
        facets = np.flatnonzero(reach[entry]).astype(np.int32)
        return InspectedRows(np.zeros((1, 3)), 1, len(reach[entry]), np.array([0, len(facets)]), facets)

    models = {e: SimpleNamespace(candidates=np.asarray(c, dtype=float), body_radius=0.05) for e, c in enumerate(candidates)}
    scenario = SimpleNamespace(utility=SimpleNamespace(min_separation=min_separation),
                               cameras=[SimpleNamespace(id=f"cam-{e + 1}", entry=e) for e in models])
    return SimpleNamespace(models=models, inspected_rows=inspected_rows, scenario=scenario)


def test_a_common_facet_or_a_shared_place_makes_neighbours_and_nothing_else():
    far = [[[0.0, 0.0, 0.0]], [[10.0, 0.0, 0.0]], [[0.25, 0.0, 0.0]]]
    # 1 and 2: far apart but a facet in common; 1 and 3: nothing in common but 0.25 m apart (< 0.3 m)
    problem = _stub([[True, False, False], [True, True, False], [False, False, True]], far, min_separation=0.3)
    assert neighbour_entries(problem) == {0: {0, 1, 2}, 1: {0, 1}, 2: {0, 2}}
    # 0.25 m is clear of a 0.2 m separation and of the body spheres (0.1 m): 1 and 3 are not neighbours
    apart = _stub([[True, False, False], [True, True, False], [False, False, True]], far, min_separation=0.2)
    assert neighbour_entries(apart) == {0: {0, 1}, 1: {0, 1}, 2: {2}}
    assert neighbour_graph(apart).degree() == {"min": 0, "median": 1.0, "max": 1}
