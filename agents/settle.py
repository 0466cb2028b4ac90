"""Settling a recalled arrangement before the negotiation starts (case-based learning, beyond thesis 4.9).

A moved scene's stored arrangement, carried over and snapped to the new candidates, is close to a good
placement but rarely a fixed point of the negotiation: the agents would spend rounds of messages on the
last small moves. Every agent that recalls the same case can instead play those moves out alone, in
the same order with the same numbers, and so start where the negotiation would have stopped: one round
of FPs then ends it. Only moves the negotiation itself would make are played: an agent's best action when
it gains more than phi, and in coverage mode the pair moves of :func:`agents.decision.best_pair_move`.
"""
from __future__ import annotations

import numpy as np

from agents.action_history import ActionHistory
from agents.decision import best_pair_move, evaluate_actions
from agents.knowledge import KnowledgeBase
from agents.mental_model import MentalModel
from scene.scenario import UtilitySpec
from scene.ragged import union_mask
from scene.utility import adjusted_utility, shared_counts, weighted_share

MAX_MOVES = 100
"""Every move gains more than phi, so play ends; this only bounds a pathological case."""


def settle(actions: dict[str, int], tables: dict[str, KnowledgeBase], spec: UtilitySpec,
           radius_of: dict[str, float]) -> dict[str, int]:
    """The arrangement ``actions`` (camera id -> action id in ``tables[id]``) after best-response moves
    in id order until none gains more than phi. Deterministic: every agent gets the same answer."""
    actions = dict(actions)
    names = sorted(actions)
    radius = max(radius_of.values(), default=0.0)
    for _ in range(MAX_MOVES):
        moved = False
        for name in names:
            evaluation = evaluate_actions(tables[name], _model_without(name, actions, tables), ActionHistory(), spec,
                                          radius_of.get(name, 0.0), radius, len(names))
            best = evaluation.best()
            current = actions[name]
            if best is not None and evaluation.utility[best] - evaluation.utility[current] > spec.phi:
                actions[name], moved = best, True
                break
        if moved:
            continue
        if spec.mode != "coverage" or not _pair_moved(actions, names, tables, spec, radius_of):
            return actions
    return actions


def _pair_moved(actions: dict[str, int], names: list[str], tables: dict[str, KnowledgeBase], spec: UtilitySpec,
                radius_of: dict[str, float]) -> bool:
    for name in names:
        partners = {peer: tables[peer] for peer in names if peer != name}
        pair = best_pair_move(tables[name], actions[name], _model_without(name, actions, tables), partners, spec,
                              radius_of.get(name, 0.0), radius_of)
        if pair is not None:
            actions[name], actions[pair.peer] = pair.action, pair.peer_action
            return True
    return False


def _model_without(name: str, actions: dict[str, int], tables: dict[str, KnowledgeBase]) -> MentalModel:
    """What ``name`` would believe of the others in this arrangement."""
    kb = tables[name]
    model = MentalModel(kb.targets.n_vertices, kb.targets.n_faces)
    for other, action in sorted(actions.items()):
        if other != name:
            table = tables[other]
            model.intend(other, table.position(action), table.target_name(action), table.reported_vertices(action),
                         table.facets_of(action))
    return model


def starting_action(name: str, stored: dict[str, tuple[np.ndarray, str]], tables: dict[str, KnowledgeBase],
                    team: set[str], repeat: bool, spec: UtilitySpec, radius_of: dict[str, float],
                    weights: dict[str, float]) -> tuple[int | None, str]:
    """Where camera ``name`` starts from a recalled case, and how it got there: (action or None, one of
    "repeat", "settled", "rejected", "own"). ``stored``: camera id -> (position (3,) float, metres;
    target name), the case's arrangement carried into this scene, ``name``'s own included; ``team``: every
    camera's id.

    - A repeat (``repeat``: the case is of this scene, unmoved): its own stored action, where this
      scene's negotiation ended; settling it again only costs (a second run of a 64-camera plant spent
      ~4.5 s of CPU an agent on it, every agent playing the whole team's moves).
    - The case holds the whole team and this agent has every camera's table: the arrangement settled,
      or None (rejected) if it is worth less than round 0 without a case.
    - Else its own stored position, snapped. Under the local protocol a camera stores only the cameras
      it knew, its neighbourhood, and their best moves depend on cameras it does not know: settled as if
      they were the team, 13 of 36 moved away from the parts the unknown ones covered, and a repeated
      run ended 0.07 points of coverage below the first.
    """
    own = snap(tables[name], *stored[name]), "repeat" if repeat else "own"
    if repeat or set(stored) != team or not team <= set(tables):
        return own
    snapped = {other: snap(tables[other], position, target) for other, (position, target) in stored.items()}
    if None in snapped.values():
        return own
    settled = settle(snapped, tables, spec, radius_of)
    if not worth_recalling(settled, tables, spec, radius_of, weights)[0]:
        return None, "rejected"
    return settled[name], "settled"


def snap(table: KnowledgeBase, position: np.ndarray, target: str) -> int | None:
    """The action of ``table`` nearest to ``position`` looking at ``target`` (None: no such target)."""
    if target not in table.targets.names:
        return None
    same_target = table.aimed_at(table.targets.target_index(target))
    return int(same_target[np.argmin(np.linalg.norm(table.position(same_target) - position, axis=1))])


def selfish(tables: dict[str, KnowledgeBase], spec: UtilitySpec, radius_of: dict[str, float]) -> dict[str, int]:
    """Round 0 without a case: each camera's best action with nobody else placed yet."""
    radius = max(radius_of.values(), default=0.0)
    arrangement = {}
    for name in sorted(tables):
        kb = tables[name]
        best = evaluate_actions(kb, MentalModel(kb.targets.n_vertices, kb.targets.n_faces), ActionHistory(), spec,
                                radius_of.get(name, 0.0), radius, len(tables)).best()
        if best is not None:
            arrangement[name] = best
    return arrangement


def worth_recalling(settled: dict[str, int], tables: dict[str, KnowledgeBase], spec: UtilitySpec,
                    radius_of: dict[str, float], weights: dict[str, float]) -> tuple[bool, float, float]:
    """Whether a recalled, settled arrangement is worth starting from: (at least as good as the selfish
    round 0, its value, round 0's value). Among new occluders a case may be worth less than none."""
    recalled = arrangement_value(settled, tables, spec, weights)
    unaided = arrangement_value(selfish(tables, spec, radius_of), tables, spec, weights)
    return recalled >= unaided, recalled, unaided


def arrangement_value(actions: dict[str, int], tables: dict[str, KnowledgeBase], spec: UtilitySpec,
                      weights: dict[str, float]) -> float:
    """What an arrangement is worth to the team: in coverage mode the (weighted) share of target area inspected,
    in thesis mode the global utility of eq 4.4 (overlap-adjusted, no conflict term)."""
    names = sorted(actions)
    if not names:
        return 0.0
    targets = tables[names[0]].targets
    if spec.mode == "coverage":
        return weighted_share(targets, union_mask([tables[n].facets_of(actions[n]) for n in names], targets.n_faces))
    shared = shared_counts([tables[n].visible.ids(actions[n]) for n in names], targets.n_vertices)
    return float(sum(weights.get(n, 1.0) * adjusted_utility(tables[n].mu[actions[n]], int(k), targets, spec.gamma, 0.0)
                     for n, k in zip(names, shared)))
