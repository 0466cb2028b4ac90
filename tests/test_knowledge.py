"""An agent's knowledge base (agents/knowledge.py): an action's position and target come from its number
(action a = candidate a // T looking at target a % T), as the per-action arrays it once held had them."""
from __future__ import annotations

import numpy as np

from agents.knowledge import KnowledgeBase
from conftest import ROOT
from scene.problem import build_problem
from scene.scenario import load_scenario


def test_an_actions_position_and_target_are_its_candidates_and_its_aim():
    problem = build_problem(load_scenario(ROOT / "scenarios" / "multi_target_3cams.yaml", mode="coverage"))
    kb = KnowledgeBase.of_entry(problem, 0)
    n_targets = len(problem.scene.targets.names)
    assert n_targets > 1 and kb.n_actions == len(kb.candidates) * n_targets == len(kb.inspected)
    actions = np.arange(kb.n_actions)
    np.testing.assert_array_equal(kb.position(actions), np.repeat(kb.candidates, n_targets, axis=0))
    np.testing.assert_array_equal(kb.target_of(actions), np.tile(np.arange(n_targets), len(kb.candidates)))
    last = kb.n_actions - 1
    assert kb.position(last).shape == (3,) and kb.target_name(last) == problem.scene.targets.names[-1]
    for target in range(n_targets):
        aimed = kb.aimed_at(target)
        assert len(aimed) == len(kb.candidates) and set(kb.target_of(aimed)) == {target}
