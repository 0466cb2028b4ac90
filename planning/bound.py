"""A certificate for an arrangement: a proven upper bound on the coverage any arrangement of the same
cameras could reach, from the feature tables alone (no MILP).

Coverage f (the share of target area inspected by at least one camera) is monotone and submodular, so
for the best arrangement OPT and any arrangement S: f(OPT) <= f(S u OPT) <= f(S) + sum over OPT's
actions o of the area o adds to S. OPT takes ``count[e]`` actions of camera entry e, at distinct
positions (two cameras at one position conflict), so that sum is at most, per entry, the ``count[e]``
largest of each candidate position's best gain over its targets. Conflicts between cameras only shrink
the set OPT is chosen from: the bound holds with them. It is also capped by what every action together
inspects. Nemhauser, Wolsey & Fisher (1978) give the inequality. It is loose where cameras overlap; the
MILP's linear relaxation (planning/optimum.py) is usually tight, and the certificate takes the lower.
"""
from __future__ import annotations

import math

import numpy as np

from planning.instance import Instance, instance_of
from planning.optimum import PROVEN, relaxation_bound
from scene.evaluation import Placement, inspected_union
from scene.problem import Problem
from scene.types import BoolArray

LP_TIME_S = 10.0
"""How long the linear relaxation may take (measured: 1.4-8 s on the bundled scenarios, 2 loaded cores)."""
CERTIFICATE_MB = 512
"""The largest dense action x facet matrix the linear relaxation is built from; a bigger scene (a plant
floor) is certified by the submodular bound alone, from the sparse rows."""


def coverage_bound(instance: Instance, covered: BoolArray) -> float:
    """Upper bound on the covered share of target area, given what one arrangement covers.

    covered : (F,) bool, the facets arrangement S inspects; returns a share in [0, 1].
    """
    areas = instance.areas
    free = np.where(covered, 0.0, areas)
    everything = covered.copy()
    gain = 0.0
    for inspected, count in zip(instance.inspected, instance.count):
        per_position = (inspected @ free).reshape(-1, instance.n_targets).max(axis=1, initial=0.0)
        gain += float(np.sort(per_position)[::-1][:count].sum())
        everything[inspected.indices] = True
    total = float(areas.sum())
    return min(float(areas[covered].sum()) + gain, float(areas[everything].sum())) / total


def certificate(instance: Instance, covered: BoolArray, coverage: float, lp_time_s: float = LP_TIME_S) -> dict:
    """``{"bound", "bound_method", "gap"}`` for result.json: the tighter of the submodular bound and the
    MILP's linear relaxation (when HiGHS solves it within ``lp_time_s``; else its multipliers improved by
    subgradient descent); gap = 1 - coverage / bound (0: proven optimal). The bound is rounded up to 6 decimals (rounded to nearest, a bound at the coverage
    reached fell below it)."""
    bound, method = coverage_bound(instance, covered), "submodular"
    # the relaxation can only lower the bound towards the coverage: once they are within PROVEN it has
    # nothing left to prove (cell_16cams: 3-10 s of LP after a run, for a gap of 1e-6 either way)
    small = instance.dense_bytes() <= CERTIFICATE_MB * 2**20
    if small and bound - coverage > PROVEN * bound:
        relaxed, how = relaxation_bound(instance, coverage, lp_time_s)
        if relaxed < bound:
            bound, method = relaxed, how
    bound = min(math.ceil(bound * 1e6) / 1e6, 1.0)
    gap = max(round(1.0 - coverage / bound, 6), 0.0) if bound > 0 else 0.0
    return {"bound": bound, "bound_method": method, "gap": gap}


def certify(problem: Problem, placements: list[Placement], coverage: float, instance: Instance | None = None) -> dict:
    """The certificate of ``placements`` (which reach ``coverage``) in a scene. ``instance``: the
    problem's, if already built."""
    instance = instance if instance is not None else instance_of(problem)
    return certificate(instance, inspected_union(problem, placements), coverage)
