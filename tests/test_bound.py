"""The coverage certificate: the bound is never below the exact optimum (random small instances, a
bundled scenario), never below the arrangement it certifies, and exact when nothing is left to add."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import ROOT
from planning.baselines import selfish_placement
from planning.bound import certificate, coverage_bound
from planning.instance import Instance, covered_by, covered_share, greedy_actions, instance_of, placements_of
from planning.optimum import relaxation_bound, solve_coverage
from scene.evaluation import evaluate, inspected_union
from scene.problem import build_problem
from scene.scenario import load_scenario
from test_optimum import brute_force, instances


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(), st.integers(0, 2**32 - 1))
def test_the_bound_is_never_below_the_optimum(instance, seed):
    optimum = brute_force(instance)
    if optimum is None:
        return
    rng = np.random.default_rng(seed)
    # any arrangement S, good or bad, even one breaking the conflict rule: the bound holds for all
    actions = [sorted(rng.choice(i.shape[0], size=min(c, i.shape[0]), replace=False).tolist())
               for i, c in zip(instance.inspected, instance.count)]
    bound = coverage_bound(instance, covered_by(instance, actions))
    assert bound >= optimum - 1e-9
    assert bound >= covered_share(instance, actions) - 1e-9
    assert bound <= 1.0 + 1e-12


def test_the_bound_is_exact_when_nothing_is_left_to_add():
    # two candidates of one target, two cameras: both taken cover everything any action covers
    inspected = np.array([[1, 1, 0, 0], [0, 0, 1, 0]], dtype=bool)
    instance = Instance([np.array([[0.0, 0, 0], [1.0, 0, 0]])], [inspected], [0.0], [2],
                        np.array([1.0, 2.0, 3.0, 4.0]), 1, 0.0)
    covered = covered_by(instance, [[0, 1]])
    assert coverage_bound(instance, covered) == pytest.approx(6.0 / 10.0)
    assert certificate(instance, covered, 0.6)["gap"] == pytest.approx(0.0, abs=1e-5)
    # one camera at candidate 1 (facet 2, area 3): candidate 0 would add facets 0 and 1 (area 3), so the
    # bound is 3/10 + 3/10, and the optimum is 3/10: the bound is valid, not tight
    one = Instance(instance.positions, [inspected], [0.0], [1], instance.areas, 1, 0.0)
    assert coverage_bound(one, covered_by(one, [[1]])) == pytest.approx(0.6)


def test_the_bound_tops_the_optimum_of_a_bundled_scenario():
    problem = build_problem(load_scenario(ROOT / "scenarios" / "multi_target_2cams.yaml"))
    instance = instance_of(problem)
    optimum = solve_coverage(instance)
    assert optimum.optimal
    for placements in (selfish_placement(problem), placements_of(problem, greedy_actions(instance))):
        covered = inspected_union(problem, placements)
        assert coverage_bound(instance, covered) >= optimum.share - 1e-9
    # certifying the optimum itself: the linear relaxation proves it (nearly) optimal
    covered = inspected_union(problem, placements_of(problem, optimum.actions))
    assert coverage_bound(instance, covered) >= optimum.share - 1e-9
    relaxed, method = relaxation_bound(instance, optimum.share)
    assert method == "lp-relaxation" and optimum.share - 1e-9 <= relaxed
    # time enough for the LP on a loaded machine (the default 10 s ran out beside three other jobs)
    found = certificate(instance, covered, optimum.share, lp_time_s=300.0)
    assert found["bound"] >= optimum.share and found["gap"] < 0.05


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances())
def test_the_linear_relaxation_is_never_below_the_optimum(instance):
    optimum = brute_force(instance)
    if optimum is None:
        return
    relaxed, _ = relaxation_bound(instance, 0.0)
    assert relaxed >= optimum - 1e-9


def test_a_scene_too_big_for_the_relaxation_is_certified_by_the_submodular_bound(monkeypatch):
    """Past CERTIFICATE_MB of dense matrix (a plant floor) no LP is built: the bound is the submodular one,
    from the sparse rows, still a bound; with the LP, the bound is no looser."""
    import planning.bound as bound

    problem = build_problem(load_scenario(ROOT / "scenarios" / "multi_target_2cams.yaml"))
    placements = selfish_placement(problem)
    coverage = evaluate(problem, placements)["coverage"]["all"]
    monkeypatch.setattr(bound, "CERTIFICATE_MB", 0)
    alone = bound.certify(problem, placements, coverage)
    assert alone["bound_method"] == "submodular" and alone["bound"] >= coverage
    assert alone["gap"] == pytest.approx(1 - coverage / alone["bound"], abs=1e-6)
    monkeypatch.setattr(bound, "CERTIFICATE_MB", 512)
    with_lp = bound.certify(problem, placements, coverage)
    assert coverage <= with_lp["bound"] <= alone["bound"] and with_lp["bound_method"] == "lp-relaxation"


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances())
def test_subgradient_descent_never_bounds_below_the_optimum(instance):
    """Whatever multipliers descent ends on, the certified bound tops the brute-force optimum (and the
    LP's bound, which is the least any multipliers give, up to the solver's tolerance)."""
    import time

    from planning.model import build_model
    from planning.subgradient import subgradient_bound

    optimum = brute_force(instance)
    if optimum is None:
        return
    model = build_model(instance)
    total = float(instance.areas.sum())
    descent = subgradient_bound(model.groups, model.weights, model.offsets, instance.count, instance.n_targets,
                                optimum * total, time.monotonic() + 0.5) / total
    relaxed, _ = relaxation_bound(instance, optimum)
    assert descent >= optimum - 1e-9 and descent >= relaxed - 1e-6


def test_without_the_lp_the_bound_is_descents_and_tight(monkeypatch):
    """multi_target_3cams with no LP duals in time (as a 16k-facet scan's LP had none after 42 s): the optimum's
    bound is proven by subgradient descent, within 2% of the LP's, and says so."""
    from planning import optimum

    instance = instance_of(build_problem(load_scenario(ROOT / "scenarios" / "multi_target_3cams.yaml",
                                                       mode="coverage")))
    with_lp = solve_coverage(instance, time_limit_s=30.0, gap=1.0)  # gap 1: no branch and bound
    monkeypatch.setattr(optimum, "_RELAXED", {})
    monkeypatch.setattr(optimum, "TableCache", type("NoCache", (), {"in_force": staticmethod(lambda: None)}))
    monkeypatch.setattr(optimum, "solve_relaxation", lambda *a, **k: None)
    alone = solve_coverage(instance, time_limit_s=30.0, gap=1.0)
    assert with_lp.bound_method == "lp-relaxation" and alone.bound_method == "subgradient"
    assert alone.share == with_lp.share and with_lp.bound - 1e-6 <= alone.bound <= with_lp.bound * 1.02
