"""Compiled per-segment loops of the visibility test (numba, ``nogil``): the ray set-up, the
self-occlusion test and the grazing check run in one pass over each batch instead of a dozen numpy
passes, and without the GIL, so that threads splitting a batch run on every core (Embree releases
the GIL too). The geometry is documented in scene/visibility.py and scene/self_occlusion.py.
"""
from __future__ import annotations

import numba
import numpy as np

KERNEL = dict(nogil=True, cache=True, boundscheck=False)


@numba.njit(**KERNEL)
def behind(cameras: np.ndarray, camera_index: np.ndarray, vertex_ids: np.ndarray, row_of: np.ndarray,
           plane_offsets: np.ndarray, normals: np.ndarray, heights: np.ndarray, margin: np.float32) -> np.ndarray:
    """(n,) bool: the camera lies more than ``margin`` behind every incident plane of the vertex.

    cameras : (m, 3) float32, centred; camera_index, vertex_ids : (n,) int64
    row_of : (V,) int64, eligible row of each vertex or -1; plane_offsets : (E + 1,) int64 CSR into
    normals (K, 3) float32 and heights (K,) float32 (n . p, centred)
    """
    out = np.zeros(len(vertex_ids), dtype=np.bool_)
    for k in range(len(vertex_ids)):
        row = row_of[vertex_ids[k]]
        if row < 0:
            continue
        c = camera_index[k]
        cx, cy, cz = cameras[c, 0], cameras[c, 1], cameras[c, 2]
        highest = np.float32(-np.inf)
        for j in range(plane_offsets[row], plane_offsets[row + 1]):
            h = normals[j, 0] * cx + normals[j, 1] * cy + normals[j, 2] * cz - heights[j]
            if h > highest:
                highest = h
        out[k] = highest < -margin
    return out


@numba.njit(**KERNEL)
def rays(cameras: np.ndarray, camera_index: np.ndarray, vertices: np.ndarray, vertex_ids: np.ndarray,
         tolerance: np.float32):
    """Origins (n, 3), unit directions (n, 3) and lengths to cast (n,) of the segments camera -> vertex,
    starting ``tolerance`` after the camera and ending ``tolerance`` before the vertex (float32, centred)."""
    n = len(vertex_ids)
    origins = np.empty((n, 3), dtype=np.float32)
    directions = np.empty((n, 3), dtype=np.float32)
    tfar = np.empty(n, dtype=np.float32)
    for k in range(n):
        c, v = camera_index[k], vertex_ids[k]
        dx = vertices[v, 0] - cameras[c, 0]
        dy = vertices[v, 1] - cameras[c, 1]
        dz = vertices[v, 2] - cameras[c, 2]
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        scale = np.float32(1.0) / max(length, np.float32(1e-30))
        dx, dy, dz = dx * scale, dy * scale, dz * scale
        directions[k, 0], directions[k, 1], directions[k, 2] = dx, dy, dz
        origins[k, 0] = cameras[c, 0] + tolerance * dx
        origins[k, 1] = cameras[c, 1] + tolerance * dy
        origins[k, 2] = cameras[c, 2] + tolerance * dz
        tfar[k] = length - np.float32(2.0) * tolerance
    return origins, directions, tfar


@numba.njit(**KERNEL)
def incident_hits(prim: np.ndarray, vertex_ids: np.ndarray, corner_targets: np.ndarray) -> np.ndarray:
    """(n,) int8: 0 no hit, 1 a hit on a triangle not incident to the vertex (blocked), 2 a hit on an
    incident one (grazing: to be followed)."""
    out = np.zeros(len(prim), dtype=np.int8)
    for k in range(len(prim)):
        p = prim[k]
        if p < 0:
            continue
        v = vertex_ids[k]
        out[k] = 2 if (corner_targets[p, 0] == v or corner_targets[p, 1] == v or corner_targets[p, 2] == v) else 1
    return out
