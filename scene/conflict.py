"""When two cameras conflict (SPEC 3.6): plain arithmetic, shared by agents, planners and checks."""
from __future__ import annotations

import numpy as np

from scene.types import FloatArray

SAME_POINT = 1e-9
"""Two cameras never share a point, even with no separation and no body radius."""
ROWS_PER_PASS = 2048


def distances(positions: FloatArray, others: FloatArray) -> FloatArray:
    """positions (A, 3), others (P, 3), metres -> (A, P) float, metres. A block of rows at a time: the
    (A, P, 3) differences at once took 8 MB at 22,772 actions and 15 peers (34 MB with 63), several
    times over in temporaries, in every agent every round."""
    out = np.empty((len(positions), len(others)), dtype=np.float64)
    for start in range(0, len(positions), ROWS_PER_PASS):
        block = positions[start:start + ROWS_PER_PASS]
        out[start:start + len(block)] = np.linalg.norm(block[:, None, :] - others[None, :, :], axis=2)
    return out


def conflict_limit(min_separation: float, radius_a, radius_b):
    """Distance under which two camera positions conflict (SPEC 3.6); scalars (a float) or arrays. Two
    scalars in plain floats, the same value without numpy's overhead: every agent asks it of each
    neighbour every round (:func:`conflict`)."""
    if np.ndim(radius_a) == 0 and np.ndim(radius_b) == 0:
        return max(min_separation, float(radius_a) + float(radius_b), SAME_POINT)
    return np.maximum(np.maximum(min_separation, np.asarray(radius_a) + np.asarray(radius_b)), SAME_POINT)


def conflict(a: FloatArray, b: FloatArray, radius_a: float, radius_b: float, min_separation: float) -> bool:
    """SPEC 3.6: closer than ``min_separation`` or body spheres intersecting. The distance is
    ``np.linalg.norm``'s arithmetic (the square root of the difference's dot with itself), to the bit,
    without its overhead."""
    difference = np.asarray(a) - np.asarray(b)
    distance = float(np.sqrt(difference.dot(difference)))
    return distance < conflict_limit(min_separation, radius_a, radius_b)


def near_box(points: FloatArray, others: FloatArray, limit) -> np.ndarray:
    """(P,) bool: which of ``others`` (P, 3) metres come within ``limit`` metres (a scalar or (P,)) of the
    bounding box of ``points`` (n, 3), a nanometre of slack against rounding: the others cannot come
    within it of any of the points, and need no distances to them."""
    gap = np.maximum(np.maximum(points.min(axis=0) - others, others - points.max(axis=0)), 0.0)
    return np.linalg.norm(gap, axis=1) <= np.asarray(limit) + 1e-9
