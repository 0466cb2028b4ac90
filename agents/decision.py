"""The decision module's arithmetic: expected utility of every action given the mental model
(SPEC section 4), feasibility against the others' intentions (SPEC 3.6), and confidence (eqs 4.8-4.10).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.action_history import ActionHistory
from agents.knowledge import KnowledgeBase, frame_mask, frame_positions
from agents.mental_model import MentalModel
from scene.conflict import conflict_limit, distances, near_box
from scene.scenario import UtilitySpec
from scene.types import BoolArray, FloatArray, IntArray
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


def conflict_mask(distance: FloatArray, spec: UtilitySpec, radius: float, other_radii: FloatArray) -> BoolArray:
    """(n,) bool: each of n positions conflicts with some other intended position; ``distance`` (n, P)
    metres from each to the P others'."""
    return np.any(distance < conflict_limit(spec.min_separation, radius, other_radii[None, :]), axis=1)


def evaluate_actions(kb: KnowledgeBase, model: MentalModel, history: ActionHistory, spec: UtilitySpec,
                     body_radius: float, other_radius: float, n_live: int) -> Evaluation:
    """Every action's expected utility given the others' current intentions.

    thesis mode: (1 - P_c) (mu - gamma 100 V_int / V_total), eq 4.5/4.6.
    coverage mode: 100 x the target area only this agent would inspect (its marginal contribution), each
    facet's area times its target's weight, over the whole target area.
    """
    others = model.positions()
    if spec.mode == "coverage":  # only conflicts count: the others too far from all my candidates need no distances
        others = others[near_box(kb.candidates, others, conflict_limit(spec.min_separation, body_radius, other_radius))]
    distance = distances(kb.candidates, others)  # (C, P): a position's, whatever the target
    feasible = kb.by_action(~conflict_mask(distance, spec, body_radius, np.full(len(others), other_radius)))
    if spec.mode == "coverage":
        taken = kb.in_frame(model.others_inspected())
        utility = 100.0 * (kb.inspected.dot(np.where(taken, 0.0, kb.frame_values))) / kb.targets.total_area
    else:
        shared = kb.visible.count_common(model.others_visible())
        n_conflicts = history.conflict_counts(kb.candidates, spec.min_separation)
        p_conflict = kb.by_action(conflict_probability(distance, n_conflicts, n_live, spec.conflict_scale))
        utility = adjusted_utility(kb.mu, shared, kb.targets, spec.gamma, p_conflict)
    return Evaluation(utility, feasible)


PAIR_SHORTLIST = 64
"""Actions of each of the two agents considered for a pair move: the best by their own marginal area."""


@dataclass(frozen=True)
class PairMove:
    """Move to ``action`` because ``peer``'s best answer to it, ``peer_action``, then lifts the coverage
    of the two together by ``gain`` points above what they cover now."""

    action: int
    peer: str
    peer_action: int
    gain: float


PAIR_BOUND_SLACK = 1e-9
"""Points added to a pair's bound before it is compared: the bound and a pair's gain are sums of the same
areas in other orders, so they may differ by rounding (~1e-13 points), never by this much."""


def best_pair_move(kb: KnowledgeBase, current: int, model: MentalModel, peer_kbs: dict[str, KnowledgeBase],
                   spec: UtilitySpec, radius: float, radius_of: dict[str, float]) -> PairMove | None:
    """Coverage mode's way out of a Nash equilibrium: the best joint re-choice of this agent and one peer,
    everyone else fixed (each pair of shortlisted actions, conflicts excluded), if it gains more than
    ``spec.phi``. ``peer_kbs`` holds the action tables of the peers this agent can plan for.

    A move to ``action`` alone lowers the coverage, but the peer's best response then beats the old
    pair by ``gain``: as that response's gain exceeds this agent's gain of moving back, the peer moves
    next and every two moves raise the coverage by more than phi, so the negotiation still ends.
    """
    intentions = model.intentions()
    names = list(intentions)
    partners = [p for p in sorted(peer_kbs) if p in intentions]
    if not partners:
        return None
    scale = 100.0 / kb.targets.total_area
    positions = np.array([intentions[n].position for n in names])
    radii = np.array([radius_of.get(n, 0.0) for n in names])
    held = [intentions[n].inspected for n in names]
    column = {n: k for k, n in enumerate(names)}
    tables = _PartnerTables(positions, radii, held, kb.targets.face_values, spec)
    best: PairMove | None = None
    for peer in partners:
        k, peer_kb = column[peer], peer_kbs[peer]
        # the facets the pair's sums run over: what either table reaches, and what the peer holds now
        frame = np.union1d(np.union1d(kb.frame, peer_kb.frame), held[k])
        free = tables.partner_free_area(frame, k)
        now = _placed(kb, [current], frame)[0] | frame_mask(frame, held[k])
        # the pair together covers at most the free area either can reach: most pairs, most rounds, cannot
        # gain phi, and are passed over before any table of theirs is summed
        reach = _reach(kb, frame) | _reach(peer_kb, frame)
        bound = scale * free[reach & ~now].sum()
        if bound + PAIR_BOUND_SLACK <= (spec.phi if best is None else max(spec.phi, best.gain)):
            continue
        mine = tables.shortlist(kb, radius, k)
        theirs = tables.shortlist(peer_kb, radius_of.get(peer, 0.0), k)
        if len(mine) == 0 or len(theirs) == 0:
            continue
        a, b = _placed(kb, mine, frame).astype(np.float64), _placed(peer_kb, theirs, frame).astype(np.float64)
        together = (a @ free)[:, None] + (b @ free)[None, :] - (a * free) @ b.T
        apart = np.linalg.norm(kb.position(mine)[:, None] - peer_kb.position(theirs)[None, :], axis=2)
        together[apart < conflict_limit(spec.min_separation, radius, radius_of.get(peer, 0.0))] = -np.inf
        i, j = np.unravel_index(int(np.argmax(together)), together.shape)
        gain = scale * (together[i, j] - free[now].sum())
        if mine[i] != current and gain > spec.phi and (best is None or gain > best.gain):
            best = PairMove(int(mine[i]), peer, int(theirs[j]), float(gain))
    return best


def _placed(kb: KnowledgeBase, actions, frame: IntArray) -> BoolArray:
    """(len(actions), len(frame)) bool: each action's inspected facets as columns of ``frame`` (increasing
    facet ids, ``kb.frame`` among them)."""
    rows = kb.inspected.rows(np.asarray(actions, dtype=np.int64))
    if len(frame) == len(kb.frame):
        return rows
    placed = np.zeros((len(rows), len(frame)), dtype=bool)
    placed[:, np.searchsorted(frame, kb.frame)] = rows
    return placed


def _reach(kb: KnowledgeBase, frame: IntArray) -> BoolArray:
    """(len(frame),) bool: the facets of ``frame`` some action of ``kb`` inspects."""
    return frame_mask(frame, kb.frame[kb.inspected.any_rows])


class _PartnerTables:
    """Per action table: the free area each action adds for every partner, and its conflicts with the
    others, computed once for all partners (the peers of one camera entry share one table).

    held : the facet ids each of the P others' intentions inspects; values : (F,) float, each facet's
    (weighted) area, square metres."""

    def __init__(self, positions: FloatArray, radii: FloatArray, held: list[IntArray], values: FloatArray,
                 spec: UtilitySpec):
        self.positions, self.radii, self.held, self.values, self.spec = positions, radii, held, values, spec
        self._all_held = np.concatenate(held) if held else np.zeros(0, dtype=np.int64)
        self._cache: dict[tuple[int, float], tuple[FloatArray, BoolArray]] = {}

    def partner_free_area(self, frame: IntArray, partner: int) -> FloatArray:
        """(len(frame),) float: the area of each facet of ``frame`` that no other but ``partner`` inspects."""
        return np.where(self._held_counts(frame) - frame_mask(frame, self.held[partner]) > 0, 0.0, self.values[frame])

    def _held_counts(self, frame: IntArray) -> IntArray:
        """(len(frame),) int: how many of the others' intentions inspect each facet of ``frame``."""
        return np.bincount(frame_positions(frame, self._all_held), minlength=len(frame))

    def _values(self, kb: KnowledgeBase, radius: float) -> tuple[FloatArray, BoolArray]:
        key = (id(kb), radius)
        if key not in self._cache:
            inspected_by = np.array([kb.in_frame(ids) for ids in self.held]).reshape(len(self.held), len(kb.frame))
            counts = self._held_counts(kb.frame)
            free_area = np.where((counts[None, :] - inspected_by) > 0, 0.0, self.values[kb.frame][None, :])  # (P, F_l)
            added = kb.inspected.dot(free_area.T)  # (A, P)
            distance = distances(kb.candidates, self.positions)
            blocked = kb.by_action(distance < conflict_limit(self.spec.min_separation, radius, self.radii[None, :]))
            self._cache[key] = (added, blocked)
        return self._cache[key]

    def shortlist(self, kb: KnowledgeBase, radius: float, partner: int) -> np.ndarray:
        """Ids of the PAIR_SHORTLIST actions clear of everyone but the partner that alone add the most
        free area (ties: lowest id)."""
        added, blocked = self._values(kb, radius)
        value = added[:, partner].copy()
        others_blocked = blocked.sum(axis=1) - blocked[:, partner]
        value[others_blocked > 0] = -np.inf
        order = np.argsort(-value, kind="stable")[:PAIR_SHORTLIST]
        return order[np.isfinite(value[order])]


def confidence(own: float, alpha: float, others: list[float], epsilon: float) -> str:
    """``confident`` (eq 4.8), ``lacking`` (eq 4.10) or ``undecided``; ``own``/``others`` are E(dmu_g)."""
    mean = float(np.mean(others)) if others else 0.0
    if own + alpha > mean + epsilon:
        return "confident"
    if own + alpha < mean - epsilon:
        return "lacking"
    return "undecided"
