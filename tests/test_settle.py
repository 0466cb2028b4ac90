"""A settled arrangement is a fixed point of the negotiation's moves: no camera alone (and, in coverage
mode, no pair) gains more than phi; every agent computes the same one."""
from __future__ import annotations

import numpy as np
import pytest

from agents.action_history import ActionHistory
from agents.decision import best_pair_move, evaluate_actions
from agents.knowledge import KnowledgeBase
from agents.settle import _model_without, arrangement_value, selfish, settle, snap, starting_action, worth_recalling
from conftest import ROOT
from scene.problem import build_problem
from scene.scenario import load_scenario


def three_alike(mode: str):
    """multi_target_3cams' three cameras of one entry: (spec, their table, ids, tables by id, radii)."""
    problem = build_problem(load_scenario(ROOT / "scenarios" / "multi_target_3cams.yaml", mode=mode))
    spec = problem.scenario.utility
    kb = KnowledgeBase.of_entry(problem, 0)
    names = [camera.id for camera in problem.scenario.cameras]
    radius_of = {camera.id: camera.body_radius for camera in problem.scenario.cameras}
    return spec, kb, names, {name: kb for name in names}, radius_of


@pytest.mark.parametrize("mode", ["thesis", "coverage"])
def test_settled_arrangement_is_a_fixed_point(mode):
    spec, kb, names, tables, radius_of = three_alike(mode)
    rng = np.random.default_rng(4)
    start = {name: int(a) for name, a in zip(names, rng.choice(kb.n_actions, len(names), replace=False))}
    settled = settle(start, tables, spec, radius_of)
    assert settled == settle(start, tables, spec, radius_of)
    for name in names:
        model = _model_without(name, settled, tables)
        evaluation = evaluate_actions(kb, model, ActionHistory(), spec, radius_of[name], max(radius_of.values()), 3)
        best = evaluation.best()
        assert evaluation.utility[best] - evaluation.utility[settled[name]] <= spec.phi
        assert evaluation.feasible[settled[name]]
        if mode == "coverage":
            partners = {peer: kb for peer in names if peer != name}
            pair = best_pair_move(kb, settled[name], model, partners, spec, radius_of[name], radius_of)
            assert pair is None


def test_snap_takes_the_nearest_action_on_the_target():
    problem = build_problem(load_scenario(ROOT / "scenarios" / "multi_target_3cams.yaml"))
    kb = KnowledgeBase.from_table(problem.scene.targets, problem.features(0), problem.scenario.utility.beta)
    action = snap(kb, kb.position(10) + 0.01, kb.target_name(10))
    assert action == 10
    assert snap(kb, kb.position(10), "Nothing") is None


@pytest.mark.parametrize("mode", ["thesis", "coverage"])
def test_a_recalled_arrangement_worth_less_than_round_0_is_not_used(mode):
    spec, kb, names, tables, radius_of = three_alike(mode)
    weights = {name: 1.0 for name in names}
    round_0 = selfish(tables, spec, radius_of)
    assert len(set(round_0.values())) == 1  # alike cameras: each alone picks the same best action
    value_of = kb.mu if mode == "thesis" else kb.inspected.dot(kb.targets.face_areas[kb.frame])  # an action alone
    blind = int(np.argmin(value_of))  # an action that inspects nothing, for every camera: a case gone stale
    worth, value, unaided = worth_recalling({name: blind for name in names}, tables, spec, radius_of, weights)
    assert not worth and value < unaided == arrangement_value(round_0, tables, spec, weights)
    good = settle({name: int(a) for name, a in zip(names, np.argsort(-value_of)[::7][:3])}, tables, spec, radius_of)
    assert worth_recalling(good, tables, spec, radius_of, weights)[0]  # a settled spread beats three at one spot


def test_where_a_recalled_camera_starts():
    """A repeat starts at its stored action; a case of the whole team, known whole, is settled; a case of
    a neighbourhood (the local protocol stores what a camera knew) is not settled as if it were the team."""
    spec, kb, names, tables, radius_of = three_alike("coverage")
    weights = {name: 1.0 for name in names}
    value_of = kb.inspected.dot(kb.targets.face_areas[kb.frame])
    start = {name: int(a) for name, a in zip(names, np.argsort(-value_of)[:3])}  # three near one spot
    settled = settle(start, tables, spec, radius_of)
    moved = [name for name in names if settled[name] != start[name]]
    assert moved  # else this case tells nothing apart
    name = moved[0]
    stored = {other: (kb.position(a), kb.target_name(a)) for other, a in start.items()}
    team = set(names)
    assert starting_action(name, stored, tables, team, True, spec, radius_of, weights) == (start[name], "repeat")
    assert starting_action(name, stored, tables, team, False, spec, radius_of, weights) == (settled[name], "settled")
    unknown = next(other for other in names if other != name)
    neighbourhood = {other: where for other, where in stored.items() if other != unknown}
    assert starting_action(name, neighbourhood, tables, team, False, spec, radius_of, weights) == (start[name], "own")
