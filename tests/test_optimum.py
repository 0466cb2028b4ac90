"""The MILP optimum equals brute force on small random instances; greedy reaches its guarantee and no
method beats it; on the bundled scenarios the optimum tops every baseline and the agents."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from conftest import ROOT
from planning.baselines import random_placement, selfish_placement
from planning.instance import Instance, conflicting_pairs, covered_share, greedy_actions, instance_of, placements_of
from scene.evaluation import evaluate
from planning.exhaustive import enumerate_pairs, solve_thesis
from planning.model import build_model
from planning.optimum import solve_coverage
from planning.relaxation import lagrangian_bound
from scene.problem import build_problem
from scene.scenario import load_scenario


@st.composite
def instances(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n_targets = draw(st.integers(1, 2))
    n_faces = draw(st.integers(3, 12))
    entries = draw(st.integers(1, 2))
    positions, inspected, counts = [], [], []
    for _ in range(entries):
        n_candidates = draw(st.integers(2, 5))
        positions.append(rng.integers(0, 4, size=(n_candidates, 3)).astype(float) * 0.2)  # some coincide
        inspected.append(rng.random((n_candidates * n_targets, n_faces)) < draw(st.floats(0.1, 0.6)))
        counts.append(draw(st.integers(1, 2)))
    spaced = draw(st.booleans())  # False: nothing conflicts, the setting of greedy's guarantees
    return Instance(positions, inspected, [0.05 if spaced else 0.0] * entries, counts, rng.uniform(0.1, 2.0, n_faces),
                    n_targets, 0.3 if spaced else 0.0)


def brute_force(instance: Instance) -> float | None:
    """Best covered share over every assignment that respects the conflict rule."""
    T = instance.n_targets
    node_offsets = np.cumsum([0] + [len(p) for p in instance.positions])
    conflicts = {tuple(p) for p in conflicting_pairs(instance)}
    per_entry = [list(itertools.combinations(range(instance.inspected[e].shape[0]), count))
                 for e, count in enumerate(instance.count)]
    best = None
    for choice in itertools.product(*per_entry):
        nodes = [node_offsets[e] + a // T for e, actions in enumerate(choice) for a in actions]
        if len(set(nodes)) < len(nodes):
            continue
        if any((min(a, b), max(a, b)) in conflicts for a, b in itertools.combinations(nodes, 2)):
            continue
        share = covered_share(instance, [list(actions) for actions in choice])
        best = share if best is None else max(best, share)
    return best


# found by hypothesis: greedy takes candidate 0's second action, and candidate 0 is gone for the first
GREEDY_HALF = Instance([np.array([[0.2, 0.2, 0.0], [0.4, 0.4, 0.0], [0.6, 0.6, 0.2]])],
                       [np.array([[1, 1, 0], [0, 1, 1], [0, 0, 0], [0, 1, 1], [0, 0, 0], [0, 0, 1]], dtype=bool)],
                       [0.0], [2], np.array([1.29169161, 0.86054875, 1.29621017]), 2, 0.0)


# found by hypothesis: given greedy's [0, 7] as its start, HiGHS 1.16 said "optimal" with an objective
# (the whole area) its own solution (0.902) does not have; the optimum is 0.930
HIGHS_START = Instance(
    [np.array([[0.0, 0.6, 0.0], [0.2, 0.2, 0.4], [0.2, 0.0, 0.0]]),
     np.array([[0.2, 0.2, 0.4], [0.0, 0.6, 0.4], [0.6, 0.0, 0.4], [0.0, 0.4, 0.6], [0.0, 0.6, 0.4]])],
    [np.array([[0, 0, 1, 1], [1, 0, 0, 0], [1, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 1, 0]], dtype=bool),
     np.array([[0, 1, 1, 0], [1, 0, 1, 0], [0, 0, 1, 1], [0, 0, 1, 1], [0, 1, 0, 1], [0, 0, 0, 1], [1, 0, 1, 1],
               [1, 0, 1, 1], [0, 0, 0, 0], [0, 0, 1, 0]], dtype=bool)],
    [0.0, 0.0], [1, 1], np.array([1.61214577, 0.35827206, 0.25460475, 1.43627841]), 2, 0.0)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances())
@example(GREEDY_HALF)
@example(HIGHS_START)
def test_milp_equals_brute_force_and_bounds_greedy(instance):
    expected = brute_force(instance)
    if expected is None:
        return  # no feasible placement at all
    solution = solve_coverage(instance, time_limit_s=30)
    assert solution.optimal
    assert solution.share == pytest.approx(expected, abs=1e-9)
    actions = greedy_actions(instance)
    if [len(a) for a in actions] != list(instance.count):
        return  # greedy painted itself into a corner: no full placement to compare
    greedy = covered_share(instance, actions)
    assert greedy <= solution.share + 1e-9
    if len(conflicting_pairs(instance)) == 0:
        # one camera per candidate and N per entry is a laminar matroid: greedy's guarantee is 1/2 of the
        # optimum; with one entry and one target per candidate it is a plain cardinality constraint: (1 - 1/e)
        plain = len(instance.count) == 1 and instance.n_targets == 1
        bound = 1 - 1 / math.e if plain else 0.5
        assert greedy >= bound * solution.share - 1e-9


@pytest.fixture(scope="module")
def multi_target():
    problem = build_problem(load_scenario(ROOT / "scenarios" / "multi_target_2cams.yaml"))
    for entry in problem.models:
        problem.features(entry)
    return problem


def test_no_baseline_beats_the_optimum(multi_target):
    optimum = solve_coverage(instance_of(multi_target))
    share = evaluate(multi_target, placements_of(multi_target, optimum.actions))["coverage"]["all"]
    assert share == pytest.approx(optimum.share)
    others = [selfish_placement(multi_target), placements_of(multi_target, greedy_actions(instance_of(multi_target)))]
    others += [random_placement(multi_target, seed) for seed in range(5)]
    for placement in others:
        assert evaluate(multi_target, placement)["coverage"]["all"] <= optimum.share + 1e-9


def test_thesis_optimum_two_cameras_by_enumeration(multi_target):
    """Branch-and-bound must find what scoring every conflict-free pair finds."""
    solution = solve_thesis(multi_target)
    best, _ = enumerate_pairs(multi_target)
    assert solution.value == pytest.approx(best, abs=1e-3)
    assert solution.evaluated < solution.enumeration / 100
    assert evaluate(multi_target, solution.placements)["global_utility"] == pytest.approx(solution.value, abs=1e-5)


def test_bench_table(tmp_path, capsys):
    import launcher

    assert launcher.main(["bench", str(ROOT / "scenarios" / "cube_two_cameras.yaml"), "--out", str(tmp_path)]) == 0
    import csv

    rows = list(csv.DictReader((tmp_path / "bench.csv").open()))
    methods = [row["method"] for row in rows]
    assert methods[0].startswith("optimum") and "greedy" in methods and "selfish" in methods
    assert any(m.startswith("random") for m in methods)
    assert [m for m in methods if m.startswith("agents")] == [f"agents, {mode} mode, {protocol}" for mode in
                                                              ("thesis", "coverage") for protocol in ("local", "global")]
    for row in rows:
        assert float(row["coverage"]) <= float(rows[0]["coverage"]) + 1e-9
    assert (tmp_path / "bench.md").read_text().startswith("| scenario |")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(), st.integers(0, 2**32 - 1))
def test_any_multipliers_bound_every_arrangement(instance, seed):
    """The Lagrangian certificate (planning/relaxation.py) is a bound whatever the multipliers: random
    ones, negative or past the groups' areas (clipped), never fall below brute force."""
    expected = brute_force(instance)
    assume(expected is not None)
    model = build_model(instance)
    rng = np.random.default_rng(seed)
    for multipliers in (rng.uniform(-0.5, 1.5, len(model.weights)) * model.weights, np.zeros(len(model.weights)),
                        model.weights):
        bound = lagrangian_bound(model.groups, model.weights, multipliers, model.offsets, instance.count,
                                 instance.n_targets)
        assert bound >= expected * instance.areas.sum() - 1e-12


def test_an_action_another_at_its_candidate_covers_is_left_out():
    # candidate 0: target 1 sees a subset of target 0's facets; candidate 1: two equal sets
    inspected = np.array([[1, 1, 0], [1, 0, 0], [0, 1, 1], [0, 1, 1]], dtype=bool)
    instance = Instance([np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])], [inspected], [0.0], [1],
                        np.array([1.0, 2.0, 3.0]), 2, 0.0)
    assert build_model(instance).dominator.tolist() == [0, 0, 2, 2]
    solution = solve_coverage(instance)
    assert solution.actions_kept == 2 and solution.optimal and solution.actions == [[2]]


def test_a_start_is_kept_when_there_is_no_time(multi_target):
    """With no time to search, the best given arrangement (here the optimum) is what comes back, with a
    bound that still holds."""
    instance = instance_of(multi_target)
    optimum = solve_coverage(instance)
    rushed = solve_coverage(instance, time_limit_s=0.0, starts=[optimum.actions])
    assert rushed.share == pytest.approx(optimum.share, abs=1e-12)
    assert rushed.bound >= optimum.share - 1e-12
    assert rushed.share >= covered_share(instance, greedy_actions(instance))


def test_optimum_cli_starts_from_a_result_and_reports_its_bound(tmp_path):
    import json
    import subprocess

    from launch.process import vantage_command

    scenario = str(ROOT / "scenarios" / "multi_target_2cams.yaml")
    greedy = tmp_path / "greedy.json"
    assert subprocess.run(vantage_command("greedy", scenario, "--out", str(greedy)), capture_output=True,
                          timeout=120).returncode == 0
    done = subprocess.run(vantage_command("optimum", scenario, "--start", str(greedy)), capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report["coverage"]["all"] >= json.loads(greedy.read_text())["coverage"]["all"] - 1e-12
    assert report["bound"] >= report["coverage"]["all"] - 1e-9 and report["facet_groups"] > 0
    foreign = tmp_path / "foreign.json"
    foreign.write_text(json.dumps({"agents": [{"id": "cam-1", "position": [9.0, 9.0, 9.0], "target": "Target1"}]}))
    done = subprocess.run(vantage_command("optimum", scenario, "--start", str(foreign)), capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.strip().startswith(f"vantage: error: {foreign}: --start: not an arrangement of this scenario")


def _dominators_one_by_one(inspected: np.ndarray, n_targets: int) -> np.ndarray:
    """The dominance rule candidate by candidate, as written first: the reference."""
    dominator = np.arange(len(inspected))
    sizes = inspected.sum(axis=1)
    for node in range(len(inspected) // n_targets):
        ids = np.arange(node * n_targets, (node + 1) * n_targets)
        shared = inspected[ids].astype(np.int64) @ inspected[ids].astype(np.int64).T
        for i, a in enumerate(ids):
            covers = (shared[i] == sizes[a]) & ((sizes[ids] > sizes[a]) | ((sizes[ids] == sizes[a]) & (ids < a)))
            if covers.any():
                dominator[a] = ids[int(np.argmax(np.where(covers, sizes[ids], -1)))]
    while not np.array_equal(dominator[dominator], dominator):
        dominator = dominator[dominator]
    return dominator


@pytest.mark.parametrize("n_targets", [2, 3, 6])
def test_dominance_of_all_candidates_at_once_is_the_rule_one_by_one(n_targets, monkeypatch):
    """Subsets, equal sets, empty rows and chains, in batches smaller than the candidates."""
    import planning.model

    rng = np.random.default_rng(n_targets)
    inspected = rng.random((40 * n_targets, 12)) < 0.3
    inspected[::5] = False  # empty actions
    inspected[1::7] = inspected[0::7][:len(inspected[1::7])]  # equal sets
    inspected[2:-1:9] &= inspected[3::9][:len(inspected[2:-1:9])]  # subsets
    monkeypatch.setattr(planning.model, "DOMINANCE_BYTES", 4 * n_targets * 12 * 7)  # 7 candidates a batch
    assert np.array_equal(planning.model.dominators(inspected, n_targets), _dominators_one_by_one(inspected, n_targets))
