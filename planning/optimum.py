"""The exact optimum of the coverage objective as a mixed-integer program, solved by HiGHS (highspy).

Variables: x_{e,c,t} = 1 if a camera of entry e stands at candidate c looking at target t (cameras of
one entry are interchangeable, so one binary per action of the entry, not per camera), and y_g in
[0, 1] for each group g of facets inspected by exactly the same actions (merged: same constraints).

    maximise   sum_g area_g y_g
    subject to y_g <= sum of x over the actions inspecting g
               sum_{c,t} x_{e,c,t} = number of cameras of entry e
               sum_t x_{e,c,t} <= 1                         (one camera of an entry per candidate)
               z_n + z_m <= 1 for conflicting candidates n, m (SPEC 3.6), z_n = sum_t x_n,t

HiGHS starts from the sequential-greedy placement, so a time-limited solve never reports less than
greedy, and the reported gap bounds how far the incumbent can be from the optimum.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass

import numpy as np
import highspy
from scipy.sparse import coo_matrix, csr_matrix, hstack, vstack

from planning.instance import Instance, conflicting_pairs, greedy_actions


@dataclass(frozen=True)
class Solution:
    actions: list[list[int]]
    """For each entry, the chosen action ids (c * T + t), ascending."""
    covered_area: float
    share: float
    gap: float
    seconds: float
    optimal: bool


def _model(instance: Instance):
    """Cost (n,), bounds, the constraint matrix (csr) with row bounds, and the facet groups."""
    T = instance.n_targets
    inspected = np.concatenate(instance.inspected)  # (n_actions, F)
    n_actions = len(inspected)
    # facets inspected by the same actions are one group; never-inspected groups are dropped
    groups, inverse = np.unique(inspected.T, axis=0, return_inverse=True)
    weights = np.bincount(inverse.reshape(-1), weights=instance.areas, minlength=len(groups))
    useful = groups.any(axis=1)
    groups, weights = groups[useful], weights[useful]
    n_groups = len(groups)
    offsets = np.cumsum([0] + [len(p) * T for p in instance.positions])
    n_entries = len(instance.count)
    entry_rows = coo_matrix((np.ones(n_actions), (np.repeat(np.arange(n_entries), np.diff(offsets)),
                                                   np.arange(n_actions))), shape=(n_entries, n_actions))
    node = coo_matrix((np.ones(n_actions), (np.arange(n_actions) // T, np.arange(n_actions))),
                      shape=(n_actions // T, n_actions)).tocsr()
    pairs = conflicting_pairs(instance)
    pair_rows = (node[pairs[:, 0]] + node[pairs[:, 1]]) if len(pairs) else csr_matrix((0, n_actions))
    usage = vstack([node, pair_rows])
    matrix = vstack([
        hstack([-csr_matrix(groups.astype(np.float64)), _identity(n_groups)]),  # y_g - sum x <= 0
        hstack([entry_rows, csr_matrix((n_entries, n_groups))]),                 # cameras per entry
        hstack([usage, csr_matrix((usage.shape[0], n_groups))]),                 # one per node, conflicts
    ]).tocsr()
    counts = np.asarray(instance.count, dtype=np.float64)
    lower = np.concatenate([np.full(n_groups, -highspy.kHighsInf), counts, np.full(usage.shape[0], -highspy.kHighsInf)])
    upper = np.concatenate([np.zeros(n_groups), counts, np.ones(usage.shape[0])])
    cost = np.concatenate([np.zeros(n_actions), -weights])
    return cost, matrix, lower, upper, groups, offsets, inspected


def solve_coverage(instance: Instance, time_limit_s: float = 120.0) -> Solution:
    started = time.perf_counter()
    cost, matrix, lower, upper, groups, offsets, inspected = _model(instance)
    n_actions, n = len(inspected), len(cost)
    highs = _quiet_highs()
    highs.setOptionValue("time_limit", float(time_limit_s))
    highs.setOptionValue("mip_rel_gap", 1e-9)
    highs.setOptionValue("threads", 1)  # reproducible search, and the machine has 2 cores
    highs.addCols(n, cost, np.zeros(n), np.ones(n), 0, np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0))
    highs.addRows(len(lower), lower, upper, matrix.nnz, matrix.indptr[:-1].astype(np.int32),
                  matrix.indices.astype(np.int32), matrix.data)
    highs.changeColsIntegrality(n_actions, np.arange(n_actions, dtype=np.int32),
                                np.full(n_actions, highspy.HighsVarType.kInteger))
    start = _start(instance, groups, offsets, n)
    if start is not None:
        highs.setSolution(n, np.arange(n, dtype=np.int32), start)
    highs.run()
    values = np.asarray(highs.getSolution().col_value)
    if len(values) != n or not highs.getInfo().primal_solution_status:
        raise RuntimeError(f"HiGHS found no feasible placement: {highs.modelStatusToString(highs.getModelStatus())}")
    chosen = np.flatnonzero(values[:n_actions] > 0.5)
    covered = inspected[chosen].any(axis=0)
    area = float(instance.areas[covered].sum())
    actions = [[int(a - offsets[e]) for a in chosen if offsets[e] <= a < offsets[e + 1]] for e in range(len(instance.count))]
    optimal = highs.getModelStatus() == highspy.HighsModelStatus.kOptimal
    gap = 0.0 if optimal else float(highs.getInfo().mip_gap)
    return Solution(actions, area, area / float(instance.areas.sum()), gap, time.perf_counter() - started, optimal)


def relaxation_bound(instance: Instance, time_limit_s: float = 10.0) -> float | None:
    """The optimum of the MILP's linear relaxation (x and y in [0, 1]) as a share of the target area: an
    upper bound on every arrangement's coverage, usually far tighter than the submodular one
    (planning/bound.py); None if HiGHS does not prove the LP optimum within ``time_limit_s``."""
    cost, matrix, lower, upper, *_ = _model(instance)
    highs = _quiet_highs()
    highs.setOptionValue("time_limit", float(time_limit_s))
    highs.setOptionValue("threads", 1)
    n = len(cost)
    highs.addCols(n, cost, np.zeros(n), np.ones(n), 0, np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0))
    highs.addRows(len(lower), lower, upper, matrix.nnz, matrix.indptr[:-1].astype(np.int32),
                  matrix.indices.astype(np.int32), matrix.data)
    highs.run()
    if highs.getModelStatus() != highspy.HighsModelStatus.kOptimal:
        return None
    total = float(instance.areas.sum())
    # the LP's optimum is proven to its feasibility tolerance (1e-7): a margin keeps the bound a bound
    return min((-float(highs.getInfo().objective_function_value) + 1e-6 * total) / total, 1.0)


def _start(instance: Instance, groups: np.ndarray, offsets: np.ndarray, n: int) -> np.ndarray | None:
    """The greedy placement as a full MILP solution, or None if greedy could not place every camera."""
    actions = greedy_actions(instance)
    if [len(a) for a in actions] != list(instance.count):
        return None
    x = np.zeros(offsets[-1])
    for e, ids in enumerate(actions):
        x[offsets[e] + np.asarray(ids, dtype=np.int64)] = 1.0
    y = (groups[:, x > 0.5].any(axis=1)).astype(np.float64)
    return np.concatenate([x, y])


def _quiet_highs() -> highspy.Highs:
    """A HiGHS instance without its banner, which it writes to file descriptor 1 when constructed
    (it would corrupt the JSON that ``vantage optimum`` prints)."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            highs = highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    highs.setOptionValue("output_flag", False)
    return highs


def _identity(n: int) -> csr_matrix:
    return coo_matrix((np.ones(n), (np.arange(n), np.arange(n))), shape=(n, n)).tocsr()
