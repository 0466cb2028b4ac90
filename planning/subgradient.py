"""Better Lagrangian multipliers for the coverage bound when the linear relaxation does not finish in time.

The bound of planning/relaxation.py holds for any multipliers 0 <= lambda <= w:

    L(lambda) = sum_g (w_g - lambda_g) + sum_e (the count_e best nodes of entry e, each at its best target,
                                                  valued c_a = sum of lambda_g over the groups a inspects)

L is convex and piecewise linear; a subgradient at lambda is -1 + (how many of the maximising actions
inspect g), for each group g. Projected subgradient descent with Polyak's step towards the best known
arrangement's area (Held, Wolfe & Crowder 1974) lowers it from any start, a few milliseconds a step: a
bound at any time, the LP's duals (even short of optimal) a better start than none.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.sparse import csr_matrix

from planning.relaxation import lagrangian_bound

PATIENCE = 20
"""Steps without a better bound after which the step is halved."""
SMALLEST_STEP = 1e-6
"""The step factor below which descent has nothing left to give."""


def subgradient_bound(groups: csr_matrix, weights: np.ndarray, offsets: np.ndarray, counts: list[int],
                      n_targets: int, target: float, deadline: float, start: np.ndarray | None = None) -> float:
    """The lowest bound on the covered area (units of ``weights``) found by descent until ``deadline``
    (monotonic seconds), certified as :func:`lagrangian_bound` certifies any multipliers.

    groups : (G, A) facet groups x actions; weights : (G,) areas; offsets : (E + 1,) first action of each
    entry; target : an arrangement's area (the level Polyak's step aims at); start : (G,) multipliers to
    begin from (the LP's duals), else half of each group's area."""
    by_action = groups.T.tocsr()  # (A, G): the groups each maximising action inspects
    lam = np.clip(np.abs(start), 0.0, weights) if start is not None else weights / 2
    best, factor, stale = np.inf, 2.0, 0
    while time.monotonic() < deadline and factor > SMALLEST_STEP:
        value, chosen = _maximisers(by_action @ lam, offsets, counts, n_targets)
        bound = float((weights - lam).sum()) + value
        if bound < best - 1e-12 * float(weights.sum()):
            best, best_lam, stale = bound, lam.copy(), 0
        else:
            stale += 1
            if stale >= PATIENCE:
                factor, stale = factor / 2, 0
        slope = np.bincount(by_action[chosen].indices, minlength=len(weights)) - 1.0
        slope[(lam <= 0) & (slope > 0)] = 0.0  # the projection: no descent out of the box
        slope[(lam >= weights) & (slope < 0)] = 0.0
        norm = float(slope @ slope)
        if norm == 0.0:
            break  # a maximiser whose subgradient is 0 in the box: the minimum
        lam = np.clip(lam - factor * max(bound - target, 0.0) / norm * slope, 0.0, weights)
    if not np.isfinite(best):
        best_lam = lam
    return lagrangian_bound(groups, weights, best_lam, offsets, counts, n_targets)


def _maximisers(value: np.ndarray, offsets: np.ndarray, counts: list[int], n_targets: int) -> tuple[float, np.ndarray]:
    """The inner maximum of L and its maximising actions: per entry the ``count`` best nodes, each at its
    best target. value : (A,) each action's worth."""
    total, chosen = 0.0, []
    for e, count in enumerate(counts):
        nodes = value[offsets[e]:offsets[e + 1]].reshape(-1, n_targets)
        aim = nodes.argmax(axis=1)
        worth = nodes[np.arange(len(nodes)), aim]
        top = np.argsort(worth)[::-1][:count]
        total += float(worth[top].sum())
        chosen.append(offsets[e] + top * n_targets + aim[top])
    return total, np.concatenate(chosen)
