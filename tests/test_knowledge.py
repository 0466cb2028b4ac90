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


def test_a_sparse_table_is_framed_by_the_facets_it_reaches_and_sums_as_over_the_whole_target_set():
    """A plant's table holds its rows over the facets some action inspects, in the target set's order:
    each action's facets are the scene server's, and the area each action adds over the frame is the
    sum over the whole target set, to the last bit (the same terms in the same order)."""
    problem = build_problem(load_scenario(ROOT / "scenarios" / "plant_16.yaml", mode="coverage"))
    rows = problem.inspected_rows(0)
    kb = KnowledgeBase.of_entry(problem, 0)
    targets = problem.scene.targets
    assert not rows.packs_smaller and len(kb.frame) < targets.n_faces
    np.testing.assert_array_equal(kb.frame, np.unique(rows.facets))
    for action in range(kb.n_actions):
        np.testing.assert_array_equal(kb.facets_of(action), rows.facets[rows.offsets[action]:rows.offsets[action + 1]])
    taken = np.random.default_rng(1).random(targets.n_faces) < 0.5
    weights = np.where(taken, 0.0, targets.face_values)
    # each row's weights added one by one in increasing facet order from 0.0: what agents/bit_rows.py sums
    whole = np.array([sum(weights[rows.facets[rows.offsets[a]:rows.offsets[a + 1]]].tolist(), 0.0)
                      for a in range(kb.n_actions)])
    framed = kb.inspected.dot(np.where(kb.in_frame(np.flatnonzero(taken)), 0.0, kb.frame_values))
    np.testing.assert_array_equal(framed, whole)
