"""The linear relaxation of the coverage MILP (planning/model.py) without its conflict rows, solved by
HiGHS, and a certificate of its bound that does not trust the solver's tolerances.

Any multipliers 0 <= lambda_g <= w_g on the rows y_g <= sum of x over the actions inspecting group g
bound every arrangement's covered area (Lagrangian relaxation, with y_g <= 1):

    sum_g w_g y_g <= sum_g (w_g - lambda_g) + max_x sum_a c_a x_a,   c_a = sum of lambda_g over a's groups,

the maximum over the cameras' own constraints only (per entry, ``count`` nodes, one action each;
conflicts dropped, which can only raise it). With the LP's duals as lambda this is the LP optimum, up
to the solver's tolerance, and it is a bound whatever that tolerance was.
"""
from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import highspy

ROUNDING = 1e-9
"""Relative margin for the float sums of the certificate."""


def lagrangian_bound(groups, weights: np.ndarray, multipliers: np.ndarray, offsets: np.ndarray,
                     counts: list[int], n_targets: int) -> float:
    """An upper bound on the covered area (units of ``weights``) from any multipliers, clipped to [0, w].

    groups : (G, A) bool or sparse, facet groups x actions; weights : (G,) areas; multipliers : (G,);
    offsets : (E + 1,) first action of each entry."""
    lam = np.clip(np.nan_to_num(np.abs(multipliers)), 0.0, weights)
    value = np.asarray(groups.T @ lam).reshape(-1)  # (A,) what each action's groups are worth
    inner = 0.0
    for e, count in enumerate(counts):
        nodes = value[offsets[e]:offsets[e + 1]].reshape(-1, n_targets).max(axis=1)
        inner += float(np.sort(nodes)[::-1][:count].sum())
    bound = float((weights - lam).sum()) + inner
    return bound * (1 + ROUNDING) + ROUNDING * float(weights.sum())


def solve_relaxation(loaded: Callable[[], highspy.Highs], n_groups: int, time_limit_s: float) -> np.ndarray | None:
    """Solve the model ``loaded()`` gives (its first ``n_groups`` rows are the group rows) as an LP; the
    duals of those rows, or None if no solve gave any in time. Dual simplex first, with a third of the
    time (2 s on cell_16cams, where interior point takes 31 s), then interior point with the rest (13 s
    on a 17k-facet open scan, where dual simplex had not finished after 87 s). Duals short of optimal
    still certify a bound, a looser one."""
    deadline = time.monotonic() + time_limit_s
    duals = None
    for options, share in (({"solver": "simplex"}, 1 / 3), ({"solver": "ipm", "run_crossover": "off"}, 1.0)):
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            break
        highs = loaded()  # a fresh one: HiGHS counts its time limit from the object's first run
        for name, value in options.items():
            highs.setOptionValue(name, value)
        highs.setOptionValue("time_limit", float(remaining * share))
        highs.run()
        solution = highs.getSolution()
        if solution.dual_valid and len(solution.row_dual) >= n_groups:
            duals = np.asarray(solution.row_dual)[:n_groups]
            if highs.getModelStatus() == highspy.HighsModelStatus.kOptimal:
                return duals
    return duals
