"""Single-swap descent on a coverage arrangement: move one camera to the action that adds most, while
that raises the covered area. The exact optimum starts from its result (a better incumbent to prune
with, and what a time-limited solve returns at worst)."""
from __future__ import annotations

import time

import numpy as np
from scipy.sparse import csr_matrix


def swap_descent(groups: csr_matrix, weights: np.ndarray, entry_of: np.ndarray, node_of: np.ndarray,
                 pairs: np.ndarray, chosen: list[int], deadline: float) -> list[int]:
    """The arrangement ``chosen`` (global action ids) after best-improvement swaps, each keeping every
    camera of its entry, one camera per node and no conflicting nodes, until none helps or ``deadline``
    (monotonic seconds) passes.

    groups : (G, A) bool sparse, the actions inspecting each facet group; weights : (G,) areas;
    entry_of, node_of : (A,) int; pairs : (k, 2) int, nodes that may not both be used."""
    chosen = list(chosen)
    neighbours: dict[int, list[int]] = {}
    for n, m in pairs.tolist():
        neighbours.setdefault(n, []).append(m)
        neighbours.setdefault(m, []).append(n)
    by_group = groups.astype(np.int64)  # counts of cameras per group, not bits
    by_action = by_group.T.tocsr()
    counts = np.asarray(by_action[chosen].sum(axis=0)).reshape(-1)
    tolerance = 1e-12 * float(weights.sum())
    while time.monotonic() < deadline:
        best = (tolerance, -1, -1)
        for i, action in enumerate(chosen):
            without = counts - by_action[action].toarray().reshape(-1)
            free = np.where(without == 0, weights, 0.0)
            gains = by_group.T @ free
            delta = np.where(_allowed(chosen, i, entry_of, node_of, neighbours), gains - gains[action], -np.inf)
            j = int(np.argmax(delta))
            if delta[j] > best[0]:
                best = (float(delta[j]), i, j)
        if best[1] < 0:
            break
        _, i, j = best
        counts += by_action[j].toarray().reshape(-1) - by_action[chosen[i]].toarray().reshape(-1)
        chosen[i] = j
    return sorted(chosen)


def _allowed(chosen: list[int], i: int, entry_of: np.ndarray, node_of: np.ndarray,
             neighbours: dict[int, list[int]]) -> np.ndarray:
    """(A,) bool: the actions camera ``i`` may move to, the others staying."""
    allowed = entry_of == entry_of[chosen[i]]
    others = {int(node_of[a]) for k, a in enumerate(chosen) if k != i}
    blocked = others.union(*(neighbours.get(n, ()) for n in others))
    if blocked:
        allowed &= ~np.isin(node_of, np.fromiter(blocked, dtype=np.int64))
    return allowed
