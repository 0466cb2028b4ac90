"""Target weights (coverage mode): ``scene.weights`` and the ``weight`` event value each target's square metre;
coverage, the agents' utilities, the planners and the certificate follow the weighted share, an unweighted
scene is valued to the bit as before, and a weight event reaches only the cameras that can inspect the target."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

import launcher
from conftest import ROOT, bundled, plant_problem
from launch.negotiation import build_result
from launch.simulation import Latency, Simulation
from planning.baselines import greedy_placement
from planning.instance import instance_of, placements_of
from planning.optimum import solve_coverage
from scene.errors import InputError
from scene.evaluation import evaluate
from scene.events import AddEvent, RemoveEvent, WeightEvent
from scene.problem import build_problem
from scene.revision import check_scene_events, revise
from scene.scenario import load_scenario
from scene.target_set import TargetSet


TWO_TARGETS = "multi_target_2cams"


def coverage_scenario(factory, weights: dict | None = None, mode: str = "coverage"):
    data = bundled(TWO_TARGETS) | {"utility": {"mode": mode}}
    if weights is not None:
        data["scene"]["weights"] = weights
    return factory.scenario(data)


@pytest.fixture(scope="module")
def two_targets(tmp_path_factory):
    """multi_target_2cams in coverage mode, its tables computed."""
    data = bundled(TWO_TARGETS) | {"utility": {"mode": "coverage"}}
    path = tmp_path_factory.mktemp("two") / "plain.yaml"
    path.write_text(yaml.safe_dump(data))
    problem = build_problem(load_scenario(path))
    problem.agents_tables()
    return problem


def weighed(problem, weights: dict):
    """``problem`` with each target of ``weights`` weighed by an event, one revision each."""
    for number, (target, weight) in enumerate(weights.items(), start=problem.revision + 1):
        problem = revise(problem, WeightEvent(kind="weight", target=target, weight=weight), number).problem
    return problem


def target_areas(targets: TargetSet) -> np.ndarray:
    return np.bincount(targets.face_target, weights=targets.face_areas, minlength=len(targets.names))


def test_unweighted_targets_value_coverage_as_before(two_targets):
    targets = two_targets.scene.targets
    assert targets.unweighted and targets.face_values is targets.face_areas
    report = evaluate(two_targets, greedy_placement(two_targets))
    assert "weighted_coverage" not in report and report["global_utility"] == round(100 * report["coverage"]["all"], 6)


def test_weights_travel_with_the_target_set_and_never_into_a_table_key(two_targets):
    targets = two_targets.scene.targets
    heavier = targets.with_weights({"Target1": 2.5})
    assert heavier.weight_of() == {"Target1": 2.5, "Target2": 1.0}
    assert TargetSet.from_bytes(heavier.to_bytes()).weight_of() == heavier.weight_of()
    assert heavier.to_bytes() != targets.to_bytes()
    assert heavier.to_bytes(geometry_only=True) == targets.to_bytes(geometry_only=True)
    revised = weighed(two_targets, {"Target1": 2.5})
    assert revised._table_key(revised.models[0]) == two_targets._table_key(two_targets.models[0])


@pytest.mark.parametrize("weights", [{"Target1": 3.0, "Target2": 0.5}, {"Target1": 0.0}])
def test_weighted_coverage_is_each_targets_share_weighed_by_its_area(two_targets, weights):
    """sum_t w_t c_t A_t / sum_t w_t A_t from the report's per-target coverage, and 100 points are all of it."""
    problem = weighed(two_targets, weights)
    report = evaluate(problem, greedy_placement(two_targets))
    areas = target_areas(problem.scene.targets)
    w = np.array([weights.get(name, 1.0) for name in problem.scene.targets.names])
    c = np.array([report["coverage"][name] for name in problem.scene.targets.names])
    assert report["weighted_coverage"] == pytest.approx(float((w * c * areas).sum() / (w * areas).sum()), rel=1e-12)
    assert report["global_utility"] == pytest.approx(100 * report["weighted_coverage"], abs=1e-6)
    assert report["weights"] == problem.scene.targets.weight_of()


def test_a_weightless_target_is_left_for_the_one_that_counts(two_targets):
    """Target2 worth nothing: the optimum, greedy and the negotiation all aim both cameras at Target1; what
    they reach is then Target1's coverage exactly; the negotiation's is greedy's or better, and the
    certificate bounds it (the bar of every coverage run)."""
    plain = Simulation(two_targets, Latency(1.0, 0.5), 0.0, 1)
    before = {a["target"] for a in result(plain, plain.run())["agents"]}
    problem = weighed(two_targets, {"Target2": 0.0})
    optimum = solve_coverage(instance_of(problem), time_limit_s=60)
    simulation = Simulation(problem, Latency(1.0, 0.5), 0.0, 1)
    negotiated = result(simulation, simulation.run())
    assert before != {"Target1"}  # unweighted, they do not both pick it: the weight is what moves them
    reports = []
    for placements in (placements_of(problem, optimum.actions), greedy_placement(problem)):
        reports.append(evaluate(problem, placements))
        assert {p.target for p in placements} == {"Target1"}
        assert reports[-1]["weighted_coverage"] == pytest.approx(reports[-1]["coverage"]["Target1"])
    assert {a["target"] for a in negotiated["agents"]} == {"Target1"}
    assert negotiated["weighted_coverage"] >= reports[1]["weighted_coverage"] - 1e-12
    assert negotiated["bound"] >= reports[0]["weighted_coverage"] - 1e-9


def result(simulation: Simulation, finals: dict) -> dict:
    scenario = simulation.scenario
    report = build_result(simulation.problem, scenario, dict.fromkeys(c.id for c in scenario.cameras), finals,
                          simulation.messages, True, simulation.final_at)
    assert report["invariants"]["ok"], report["invariants"]["violations"]
    return report


@pytest.fixture(scope="module")
def strip(tmp_path_factory):
    """Eight cells in a row, four cameras each: the far end's cameras cannot see the first cell's part."""
    return plant_problem(tmp_path_factory.mktemp("strip"), 1, 8)


def test_a_weight_event_reaches_only_the_cameras_that_can_inspect_the_target(strip):
    simulation = Simulation(strip, Latency(1.0, 0.5), 0.0, 1, stay=True)
    simulation.run()
    before = len(simulation.messages)
    record = simulation.apply(WeightEvent(kind="weight", target="Target1", weight=4.0))
    living = result(simulation, simulation.resume())
    index = strip.scene.targets.target_index("Target1")
    seeing = {e for e in strip.models
              if np.any(strip.scene.targets.face_target[strip.inspected_rows(e).facets] == index)}
    assert record["changed_entries"] == sorted(seeing) and record["recomputed_candidates"] == 0
    cameras = strip.scenario.cameras
    holders = {c.id for c in cameras if c.entry in seeing}
    near = holders | {n for c in holders for n in simulation.graph.neighbours[c]}
    told = set(record["cameras"])
    assert holders <= told <= near and told != {c.id for c in cameras}
    assert {m["sender"] for m in simulation.messages[before:]} <= told
    assert living["weights"]["Target1"] == 4.0
    fresh = Simulation(simulation.problem, Latency(1.0, 0.5), 0.0, 1)
    assert living["weighted_coverage"] >= 0.99 * result(fresh, fresh.run())["weighted_coverage"]


def test_a_weight_changes_no_row(strip):
    revised = weighed(strip, {"Target2": 0.0})
    for entry in strip.models:
        assert revised.inspected_rows(entry) is strip.inspected_rows(entry)


@pytest.mark.parametrize("events, wrong", [
    ([WeightEvent(kind="weight", target="Target9", weight=2.0)], "no target 'Target9'"),
    ([RemoveEvent(kind="remove", object="Target2"), WeightEvent(kind="weight", target="Target2", weight=2.0)],
     "no target 'Target2' at this point"),
])
def test_a_weight_event_for_no_target_is_refused_before_the_session_starts(two_targets, events, wrong):
    with pytest.raises(InputError, match=wrong):
        check_scene_events(two_targets, events)


def test_an_added_target_can_be_weighed_later(two_targets):
    events = [AddEvent(kind="add", object="Crate", mesh=str(ROOT / "scenarios" / "scenes" / "cube.obj"), target=True),
              WeightEvent(kind="weight", target="Crate", weight=2.0)]
    check_scene_events(two_targets, events)


def test_weights_that_leave_nothing_worth_inspecting_are_refused(two_targets):
    problem = weighed(two_targets, {"Target1": 0.0})
    with pytest.raises(InputError, match="every target would weigh 0"):
        revise(problem, WeightEvent(kind="weight", target="Target2", weight=0.0), 2)


def test_a_weight_in_thesis_mode_is_refused(factory):
    problem = build_problem(load_scenario(coverage_scenario(factory, mode="thesis")))
    with pytest.raises(InputError, match="utility.mode: coverage"):
        revise(problem, WeightEvent(kind="weight", target="Target1", weight=2.0), 1)


@pytest.mark.parametrize("weights, mode, field, words", [
    ({"Gearbox": 2.0}, "coverage", "scene.weights.Gearbox", "no target named 'Gearbox'"),
    ({"Target1": -1.0}, "coverage", "scene.weights.Target1", "greater than or equal to 0"),
    ({"Target1": 0.0, "Target2": 0.0}, "coverage", "scene.weights", "every target weighs 0"),
    ({"Target1": 2.0}, "thesis", "scene.weights", "utility.mode: coverage"),
])
def test_bad_weights_are_one_line(factory, tmp_path, capsys, weights, mode, field, words):
    path = coverage_scenario(factory, weights, mode)
    code = launcher.main(["greedy", str(path)])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert str(path) in lines[0] and f": {field}" in lines[0] and words in lines[0], lines[0]
