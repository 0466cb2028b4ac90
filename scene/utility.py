"""Utilities and coverage (SPEC section 4).

Local utility (eq 4.3), the overlap-adjusted utility (eqs 4.5/4.6 as SPEC
reads them), the global utility (eq 4.4) and inspected-area coverage.
"""
from __future__ import annotations

import numpy as np

from scene.target_set import TargetSet
from scene.types import BoolArray, FloatArray, IntArray


def points(counts: np.ndarray, n_vertices: int, n_edges: int, n_faces: int, beta: tuple[float, ...]) -> FloatArray:
    """mu of eq 4.3, 100 sum_k beta_k count_k / total_k; counts (..., 5) as :data:`scene.feature_table.COUNT_NAMES`."""
    totals = np.array([n_vertices] * 3 + [n_edges, n_faces], dtype=np.float64)
    return 100.0 * (np.asarray(counts, dtype=np.float64) / totals) @ np.asarray(beta, dtype=np.float64)


def local_utility(counts: np.ndarray, targets: TargetSet, beta: tuple[float, ...]) -> FloatArray:
    return points(counts, targets.n_vertices, targets.n_edges, targets.n_faces, beta)


def conflict_probability(distance: FloatArray, n_conflicts: np.ndarray, n_live: int, scale: float) -> FloatArray:
    """(A,) float: P_c of eq 4.6 for each of A positions, ``distance`` (A, k) metres to the k others':
    N_c / (s (N_total - 1)) if s >= 1 else 1 - s, clipped to [0, 1]; s = mean distance / ``scale``."""
    if distance.shape[1] == 0:
        return np.zeros(len(distance))
    s = distance.mean(axis=1) / scale
    with np.errstate(divide="ignore", invalid="ignore"):
        far = n_conflicts / (s * max(n_live - 1, 1))
    return np.clip(np.where(s >= 1.0, far, 1.0 - s), 0.0, 1.0)


def adjusted_utility(mu, shared_visible, targets: TargetSet, gamma: float, p_conflict):
    """mu_adj = (1 - P_c) (mu - gamma 100 V_int / V_total); scalars or arrays."""
    return (1.0 - p_conflict) * (mu - gamma * 100.0 * np.asarray(shared_visible) / targets.n_vertices)


def shared_counts(visible: list[IntArray], n_vertices: int) -> np.ndarray:
    """(n,) int: for each of n cameras' visible vertex ids (increasing, no repeats), how many some other
    camera also sees. Ids, not (n, V) rows: 10,000 cameras' rows of a 2,500-cell plant's vertices are 2.5 GB."""
    if not visible:
        return np.zeros(0, dtype=np.int64)
    seen_by = np.bincount(np.concatenate(visible).astype(np.int64), minlength=n_vertices)
    return np.array([int((seen_by[ids] > 1).sum()) for ids in visible], dtype=np.int64)


def coverage(targets: TargetSet, inspected: BoolArray) -> dict[str, float]:
    """Share of target area inspected, per target and ``all``; ``inspected`` is (F,) bool."""
    area = targets.face_areas
    result = {}
    for index, name in enumerate(targets.names):
        mine = targets.face_target == index
        result[name] = float(area[mine & inspected].sum() / area[mine].sum())
    result["all"] = float(area[inspected].sum() / area.sum())
    return result


def weighted_share(targets: TargetSet, inspected: BoolArray) -> float:
    """Share of the target set's worth inspected (each facet's area times its target's weight): what
    coverage mode maximises, and what its certificates bound; ``coverage(...)["all"]`` if unweighted."""
    value = targets.face_values
    return float(value[inspected].sum() / value.sum())
