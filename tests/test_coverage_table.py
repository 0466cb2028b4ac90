"""The coverage table (scene/coverage_table.py): the inspected facets of every action, computed on what a
group of candidates can reach, are the full table's to the bit; the reach it culls by holds."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import ROOT
from scene.coverage_table import ReachIndex, _groups, _patch, compute_inspected, reach
from scene.problem import build_problem
from scene.scenario import load_scenario, scenario_files

BUNDLED = scenario_files(ROOT / "scenarios")


@pytest.mark.parametrize("path", BUNDLED, ids=[p.stem for p in BUNDLED])
def test_the_culled_rows_are_the_full_tables_to_the_bit(path):
    problem = build_problem(load_scenario(path))
    for entry, model in problem.models.items():
        rows = compute_inspected(problem.scene.targets, model.optics, problem.occluder, model.candidates,
                                 problem.scenario.utility.orientation_threshold_deg)
        assert np.array_equal(rows.packed(), problem.features(entry).inspected), entry
        row_start = np.zeros(len(rows.facets), dtype=bool)
        row_start[rows.offsets[:-1][np.diff(rows.offsets) > 0]] = True
        assert np.all(np.diff(rows.facets.astype(np.int64))[~row_start[1:]] > 0)  # increasing within a row


@pytest.mark.parametrize("name", ["cell_16cams", "plant_16"])
def test_no_point_in_view_and_in_focus_lies_beyond_the_reach(name):
    """Every (candidate, aim, vertex) of the full table that is in view and in focus lies within the reach
    (and the farthest comes near it: the bound is not loose); on a plant a group's patch is a part of the
    floor, not all of it."""
    problem = build_problem(load_scenario(ROOT / "scenarios" / f"{name}.yaml"))
    targets = problem.scene.targets
    for entry, model in problem.models.items():
        table = problem.features(entry)
        good = np.unpackbits(table.in_view & table.in_focus, axis=-1, count=targets.n_vertices).astype(bool)
        c, _, v = np.nonzero(good)
        distance = np.linalg.norm(targets.vertices[v] - model.candidates[c], axis=1)
        assert distance.max() <= reach(model.optics) and distance.max() > 0.5 * model.optics.far
    if name == "plant_16":
        model = problem.models[0]
        members = _groups(model.candidates)[0]
        centre = model.candidates[members].mean(axis=0)
        patch = _patch(targets, ReachIndex.of(targets), centre, reach(model.optics) + 1.0)
        assert 0 < len(patch.face_ids) < targets.n_faces
