"""The invariants of a final arrangement (SPEC 7): no conflicts, candidate poses, agents agreeing on
the arrangement; checked by hand-made arrangements on the analytic cube and through vantage evaluate."""
from __future__ import annotations

import json

import numpy as np
import pytest

import launcher
from conftest import CUBE_FACES, CUBE_VERTICES, base_scenario
from scene.evaluation import Placement
from scene.invariants import agreement_violations, arrangement_violations
from scene.problem import build_problem
from scene.scenario import load_scenario


@pytest.fixture
def cube_problem(factory):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    return build_problem(load_scenario(factory.scenario(base_scenario())))


def test_a_clean_arrangement_has_no_violation(cube_problem):
    # candidates are voxel centres of [-3, 3]^2 x [-1, 1] with edge 1: (+-2.5, ..., +-0.5)
    placements = [Placement("cam-1", (-2.5, -2.5, 0.5), "Target1"), Placement("cam-2", (2.5, 2.5, -0.5), "Target1")]
    assert arrangement_violations(cube_problem, placements) == []


def test_two_cameras_at_one_position_conflict(cube_problem):
    placements = [Placement("cam-1", (-2.5, -2.5, 0.5), "Target1"), Placement("cam-2", (-2.5, -2.5, 0.5), "Target1")]
    (violation,) = arrangement_violations(cube_problem, placements)
    assert violation.startswith("cam-1 and cam-2 conflict: 0.000 m apart")


def test_cameras_closer_than_the_separation_conflict_and_farther_do_not(cube_problem):
    # min_separation 0.3 m (default), bodies 0.05 m: adjacent candidates are 1 m apart, so use off-grid
    # poses here only for the distance rule; they are reported as non-candidates as well
    near = [Placement("cam-1", (-2.5, -2.5, 0.5), "Target1"), Placement("cam-2", (-2.5, -2.25, 0.5), "Target1")]
    far = [Placement("cam-1", (-2.5, -2.5, 0.5), "Target1"), Placement("cam-2", (-2.5, -2.15, 0.5), "Target1")]
    assert any("conflict: 0.250 m apart" in v for v in arrangement_violations(cube_problem, near))
    assert not any("conflict" in v for v in arrangement_violations(cube_problem, far))


def test_every_conflicting_pair_of_a_crowd_is_found_in_pair_order(factory):
    """Against every pair checked by hand: a pair just inside min_separation (0.3 m) conflicts, one at it
    does not (SPEC 3.6 is strict), and the report lists pairs as a double loop over the cameras would."""
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    spec = base_scenario()
    spec["cameras"][0]["count"] = 60
    problem = build_problem(load_scenario(factory.scenario(spec)))
    rng = np.random.default_rng(7)
    positions = rng.uniform(-2.0, 2.0, size=(60, 3)) * [1.0, 1.0, 0.2]
    positions[1] = positions[0] + [0.3 - 1e-12, 0.0, 0.0]
    positions[3] = positions[2] + [0.0, 0.3, 0.0]
    placements = [Placement(f"cam-{k + 1}", tuple(p), "Target1") for k, p in enumerate(positions)]
    conflicts = [v for v in arrangement_violations(problem, placements) if "conflict" in v]
    expected = [(a, b) for a in range(60) for b in range(a + 1, 60)
                if np.linalg.norm(positions[a] - positions[b]) < 0.3]
    assert [v.split(" conflict")[0] for v in conflicts] == [f"cam-{a + 1} and cam-{b + 1}" for a, b in expected]
    assert (0, 1) in expected and (2, 3) not in expected and len(expected) > 3


def test_a_pose_off_the_candidates_is_named(cube_problem):
    placements = [Placement("cam-1", (-2.5, -2.5, 0.5), "Target1"), Placement("cam-2", (0.0, 2.0, 0.0), "Target1")]
    assert arrangement_violations(cube_problem, placements) == [
        "cam-2 at [0.0, 2.0, 0.0] is not a feasible candidate of cameras[0]"]


def test_agents_that_disagree_on_the_arrangement_are_named():
    positions = {"cam-1": (0.0, 0.0, 0.0), "cam-2": (1.0, 0.0, 0.0), "cam-3": (2.0, 0.0, 0.0)}
    agreeing = {"cam-1": {"cam-2": [1.0, 0.0, 0.0], "cam-3": [2.0, 0.0, 0.0]},
                "cam-2": {"cam-1": [0.0, 0.0, 0.0], "cam-3": [2.0, 0.0, 0.0]}}
    assert agreement_violations(agreeing, positions) == []
    dropped = {"cam-1": {"cam-2": None, "cam-3": [2.0, 0.0, 0.0]}}
    assert agreement_violations(dropped, positions) == [
        "cam-1 ended without cam-2 (it dropped cam-2, which ended at [1.0, 0.0, 0.0])"]
    stale = {"cam-3": {"cam-1": [0.0, 0.0, 0.0], "cam-2": [1.5, 0.0, 0.0]}}
    assert agreement_violations(stale, positions) == ["cam-3 holds cam-2 at [1.5, 0.0, 0.0], but cam-2 ended at [1.0, 0.0, 0.0]"]


def test_evaluate_reports_the_invariants(factory, tmp_path, capsys):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    scenario = factory.scenario(base_scenario())
    result = tmp_path / "result.json"
    for positions, ok in (([[-2.5, -2.5, 0.5], [2.5, 2.5, 0.5]], True), ([[-2.5, -2.5, 0.5], [-2.5, -2.5, 0.5]], False)):
        result.write_text(json.dumps({"agents": [{"id": f"cam-{k + 1}", "position": p, "target": "Target1"}
                                                 for k, p in enumerate(positions)]}))
        capsys.readouterr()
        assert launcher.main(["evaluate", str(scenario), str(result)]) == 0
        assert json.loads(capsys.readouterr().out)["invariants"]["ok"] is ok
