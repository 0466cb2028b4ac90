"""The decision module's arithmetic: expected utility of every action given the mental model
(SPEC section 4), feasibility against the others' intentions (SPEC 3.6), and confidence (eqs 4.8-4.10).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.action_history import ActionHistory
from agents.knowledge import KnowledgeBase
from agents.mental_model import MentalModel
from scene.candidates import conflict_limit
from scene.scenario import UtilitySpec
from scene.types import BoolArray, FloatArray
from scene.utility import adjusted_utility, conflict_probability


@dataclass(frozen=True)
class Evaluation:
    """Expected utility of every action, and which actions conflict with no other agent.

    utility : (A,) float, points; feasible : (A,) bool
    """

    utility: FloatArray
    feasible: BoolArray

    def best(self) -> int | None:
        """The best feasible action; ties go to the lowest action id, so runs are reproducible."""
        if not self.feasible.any():
            return None
        masked = np.where(self.feasible, self.utility, -np.inf)
        return int(np.argmax(masked))


def conflict_mask(positions: FloatArray, others: FloatArray, spec: UtilitySpec, radius: float,
                  other_radii: FloatArray) -> BoolArray:
    """(A,) bool: the position of each action conflicts with some other intended position."""
    if len(others) == 0:
        return np.zeros(len(positions), dtype=bool)
    distance = np.linalg.norm(positions[:, None, :] - others[None, :, :], axis=2)
    return np.any(distance < conflict_limit(spec.min_separation, radius, other_radii[None, :]), axis=1)


def evaluate_actions(kb: KnowledgeBase, model: MentalModel, history: ActionHistory, spec: UtilitySpec,
                     body_radius: float, other_radius: float, n_live: int) -> Evaluation:
    """Every action's expected utility given the others' current intentions.

    thesis mode: (1 - P_c) (mu - gamma 100 V_int / V_total), eq 4.5/4.6.
    coverage mode: 100 x the target area only this agent would inspect (its marginal contribution).
    """
    others = model.positions()
    feasible = ~conflict_mask(kb.positions, others, spec, body_radius, np.full(len(others), other_radius))
    if spec.mode == "coverage":
        covered = model.others_inspected()
        area = kb.targets.face_areas
        utility = 100.0 * (kb.inspected[:, ~covered] @ area[~covered]) / area.sum()
    else:
        shared = kb.visible[:, model.others_visible()].sum(axis=1)
        n_conflicts = history.conflict_counts(kb.positions, spec.min_separation)
        p_conflict = conflict_probability(kb.positions, others, n_conflicts, n_live, spec.conflict_scale)
        utility = adjusted_utility(kb.mu, shared, kb.targets, spec.gamma, p_conflict)
    return Evaluation(utility, feasible)


def confidence(own: float, alpha: float, others: list[float], epsilon: float) -> str:
    """``confident`` (eq 4.8), ``lacking`` (eq 4.10) or ``undecided``; ``own``/``others`` are E(dmu_g)."""
    mean = float(np.mean(others)) if others else 0.0
    if own + alpha > mean + epsilon:
        return "confident"
    if own + alpha < mean - epsilon:
        return "lacking"
    return "undecided"
