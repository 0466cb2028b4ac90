"""The linear relaxation of the coverage MILP (planning/optimum.py), solved by HiGHS's interior-point
method, and a certificate of its bound that does not trust the solver's tolerances.

Any multipliers 0 <= lambda_g <= w_g on the rows y_g <= sum of x over the actions inspecting group g
bound every arrangement's covered area (Lagrangian relaxation, with y_g <= 1):

    sum_g w_g y_g <= sum_g (w_g - lambda_g) + max_x sum_a c_a x_a,   c_a = sum of lambda_g over a's groups,

the maximum over the cameras' own constraints only (per entry, ``count`` nodes, one action each;
conflicts dropped, which can only raise it). With the LP's duals as lambda this is the LP optimum, up
to the solver's tolerance, and it is a bound whatever that tolerance was.
"""
from __future__ import annotations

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


def solve_relaxation(highs: highspy.Highs, n_groups: int, time_limit_s: float) -> np.ndarray | None:
    """Solve the model loaded in ``highs`` (its first ``n_groups`` rows are the group rows) as an LP by
    the interior-point method; the duals of those rows, or None if it did not finish in time. IPM takes
    13 s on a 16k-facet open scan where dual simplex had not finished after 120 s."""
    highs.setOptionValue("solver", "ipm")
    highs.setOptionValue("run_crossover", "off")  # the certificate needs duals, not a vertex
    highs.setOptionValue("time_limit", float(max(time_limit_s, 0.01)))
    highs.run()
    if highs.getModelStatus() != highspy.HighsModelStatus.kOptimal:
        return None
    duals = np.asarray(highs.getSolution().row_dual)
    return duals[:n_groups] if len(duals) >= n_groups else None
