"""The exact optimum of the coverage objective as a mixed-integer program (HiGHS via scipy.milp).

Variables: x_{e,c,t} = 1 if a camera of entry e stands at candidate c looking at target t (cameras of
one entry are interchangeable, so one binary per action of the entry, not per camera), and y_g in
[0, 1] for each group g of facets inspected by exactly the same actions (merged: same constraints).

    maximise   sum_g area_g y_g
    subject to y_g <= sum of x over the actions inspecting g
               sum_{c,t} x_{e,c,t} = number of cameras of entry e
               sum_t x_{e,c,t} <= 1                         (one camera of an entry per candidate)
               z_n + z_m <= 1 for conflicting candidates n, m (SPEC 3.6), z_n = sum_t x_n,t
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import coo_matrix, csr_matrix, hstack, vstack

from scene.coverage_instance import Instance, conflicting_pairs


@dataclass(frozen=True)
class Solution:
    actions: list[list[int]]
    """For each entry, the chosen action ids (c * T + t), ascending."""
    covered_area: float
    share: float
    gap: float
    seconds: float
    optimal: bool


def solve_coverage(instance: Instance, time_limit_s: float = 120.0) -> Solution:
    started = time.perf_counter()
    T = instance.n_targets
    inspected = np.concatenate(instance.inspected)  # (n_actions, F)
    n_actions = len(inspected)
    # facets with the same column of actions are one group; never-inspected groups are dropped
    groups, inverse = np.unique(inspected.T, axis=0, return_inverse=True)
    weights = np.bincount(inverse.reshape(-1), weights=instance.areas, minlength=len(groups))
    useful = groups.any(axis=1)
    groups, weights = groups[useful], weights[useful]
    n_groups = len(groups)
    cover = csr_matrix(groups.astype(np.float64))  # (G, A)
    # y_g - sum_a x_a <= 0
    constraints = [LinearConstraint(hstack([-cover, _identity(n_groups)]).tocsr(), -np.inf, 0.0)]
    # cameras per entry
    offsets = np.cumsum([0] + [len(p) * T for p in instance.positions])
    entry_rows = coo_matrix((np.ones(n_actions), (np.repeat(np.arange(len(instance.count)), np.diff(offsets)),
                                                   np.arange(n_actions))), shape=(len(instance.count), n_actions))
    constraints.append(LinearConstraint(hstack([entry_rows, csr_matrix((len(instance.count), n_groups))]).tocsr(),
                                        np.asarray(instance.count, float), np.asarray(instance.count, float)))
    # node usage z_n = sum_t x_{n,t}: at most 1, and conflicting pairs at most 1 together
    n_nodes = n_actions // T
    node_of_action = np.arange(n_actions) // T
    node = coo_matrix((np.ones(n_actions), (node_of_action, np.arange(n_actions))), shape=(n_nodes, n_actions)).tocsr()
    pairs = conflicting_pairs(instance)
    pair_rows = (node[pairs[:, 0]] + node[pairs[:, 1]]) if len(pairs) else csr_matrix((0, n_actions))
    usage = vstack([node, pair_rows]).tocsr()
    constraints.append(LinearConstraint(hstack([usage, csr_matrix((usage.shape[0], n_groups))]).tocsr(), -np.inf, 1.0))
    objective = np.concatenate([np.zeros(n_actions), -weights])
    integrality = np.concatenate([np.ones(n_actions), np.zeros(n_groups)])
    result = milp(objective, constraints=constraints, integrality=integrality,
                  bounds=Bounds(np.zeros(n_actions + n_groups), np.ones(n_actions + n_groups)),
                  options={"time_limit": time_limit_s, "mip_rel_gap": 1e-9, "disp": False})
    if result.x is None:
        raise RuntimeError(f"HiGHS found no feasible placement: {result.message}")
    chosen = np.flatnonzero(result.x[:n_actions] > 0.5)
    covered = inspected[chosen].any(axis=0)
    area = float(instance.areas[covered].sum())
    actions = [[int(a - offsets[e]) for a in chosen if offsets[e] <= a < offsets[e + 1]] for e in range(len(instance.count))]
    gap = float(getattr(result, "mip_gap", 0.0) or 0.0)
    return Solution(actions, area, area / float(instance.areas.sum()), gap, time.perf_counter() - started,
                    result.status == 0)


def _identity(n: int) -> csr_matrix:
    return coo_matrix((np.ones(n), (np.arange(n), np.arange(n))), shape=(n, n)).tocsr()
