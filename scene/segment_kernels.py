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
         skip: np.ndarray, tolerance: np.float32):
    """The rays to cast for the segments camera -> vertex not in ``skip``: origins (r, 3), unit
    directions (r, 3), lengths (r,) and which segment each is (r,); a ray starts ``tolerance`` after the
    camera and ends ``tolerance`` before the vertex (float32, centred). Zero-length ones are left out."""
    n = len(vertex_ids)
    origins = np.empty((n, 3), dtype=np.float32)
    directions = np.empty((n, 3), dtype=np.float32)
    tfar = np.empty(n, dtype=np.float32)
    which = np.empty(n, dtype=np.int64)
    r = 0
    for k in range(n):
        if skip[k]:
            continue
        c, v = camera_index[k], vertex_ids[k]
        dx = vertices[v, 0] - cameras[c, 0]
        dy = vertices[v, 1] - cameras[c, 1]
        dz = vertices[v, 2] - cameras[c, 2]
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        if length - np.float32(2.0) * tolerance <= 0:
            continue  # a vertex at the camera centre cannot be blocked
        scale = np.float32(1.0) / length
        dx, dy, dz = dx * scale, dy * scale, dz * scale
        directions[r, 0], directions[r, 1], directions[r, 2] = dx, dy, dz
        origins[r, 0] = cameras[c, 0] + tolerance * dx
        origins[r, 1] = cameras[c, 1] + tolerance * dy
        origins[r, 2] = cameras[c, 2] + tolerance * dz
        tfar[r] = length - np.float32(2.0) * tolerance
        which[r] = k
        r += 1
    return origins[:r], directions[:r], tfar[:r], which[:r]


@numba.njit(**KERNEL)
def _is_corner(corner_targets: np.ndarray, prim: int, vertex: int) -> bool:
    return corner_targets[prim, 0] == vertex or corner_targets[prim, 1] == vertex or corner_targets[prim, 2] == vertex


@numba.njit(**KERNEL)
def incident_hits(prim: np.ndarray, vertex_ids: np.ndarray, corner_targets: np.ndarray) -> np.ndarray:
    """(r,) int8 for rays to ``vertex_ids`` (r,): 0 no hit, 1 a hit on a triangle not incident to the
    vertex (blocked), 2 a hit on an incident one (grazing: to be followed)."""
    out = np.zeros(len(prim), dtype=np.int8)
    for k in range(len(prim)):
        p = prim[k]
        if p < 0:
            continue
        out[k] = 2 if _is_corner(corner_targets, p, vertex_ids[k]) else 1
    return out


@numba.njit(**KERNEL)
def hits_of_rays(prim: np.ndarray, which: np.ndarray, vertex_ids: np.ndarray, corner_targets: np.ndarray,
                 blocked: np.ndarray) -> np.ndarray:
    """Mark ``blocked[which[k]]`` for each ray k whose closest hit is not incident to its vertex; returns
    the rays whose closest hit is an incident triangle (to be followed)."""
    grazing = np.empty(len(prim), dtype=np.int64)
    g = 0
    for k in range(len(prim)):
        p = prim[k]
        if p < 0:
            continue
        if _is_corner(corner_targets, p, vertex_ids[which[k]]):
            grazing[g] = k
            g += 1
        else:
            blocked[which[k]] = True
    return grazing[:g]


@numba.njit(**KERNEL)
def convex_vertex_planes(vertices: np.ndarray, incident_offsets: np.ndarray, incident_prims: np.ndarray,
                         triangle_object: np.ndarray, closed: np.ndarray, triangle_normals: np.ndarray,
                         triangles: np.ndarray, epsilon: float):
    """The self-occlusion set-up of scene/self_occlusion.py, one pass per target vertex: (K, 3) its
    distinct incident unit normals (rounded to 12 decimals, deduplicated), (E + 1,) CSR offsets into
    them, (V,) each vertex's eligible row or -1. A vertex is eligible when its >= 3 incident triangles
    belong to one closed target and every corner of them lies on or behind every incident plane
    (within ``epsilon``, metres).

    vertices : (V, 3) float64; incident_offsets (V + 1,), incident_prims (I,) int64 CSR;
    triangle_object (N,) int64; closed (objects,) bool; triangle_normals (N, 3); triangles (N, 3, 3)
    """
    n_vertices = len(vertices)
    rows = np.full(n_vertices, -1, dtype=np.int64)
    planes = np.empty((len(incident_prims), 3), dtype=np.float64)
    offsets = np.empty(n_vertices + 1, dtype=np.int64)
    offsets[0] = 0
    n_rows, n_planes = 0, 0
    for v in range(n_vertices):
        start, stop = incident_offsets[v], incident_offsets[v + 1]
        if stop - start < 3:
            continue
        owner = triangle_object[incident_prims[start]]
        if not closed[owner]:
            continue
        one_object = True
        for i in range(start, stop):
            one_object &= triangle_object[incident_prims[i]] == owner
        if not one_object:
            continue
        found = 0  # distinct rounded normals, kept from planes[n_planes] on
        for i in range(start, stop):
            p = incident_prims[i]
            nx, ny, nz = np.round(triangle_normals[p, 0], 12), np.round(triangle_normals[p, 1], 12), np.round(triangle_normals[p, 2], 12)
            seen = False
            for j in range(n_planes, n_planes + found):
                seen |= planes[j, 0] == nx and planes[j, 1] == ny and planes[j, 2] == nz
            if not seen:
                planes[n_planes + found, 0], planes[n_planes + found, 1], planes[n_planes + found, 2] = nx, ny, nz
                found += 1
        convex = True
        for i in range(start, stop):
            for corner in range(3):
                dx = triangles[incident_prims[i], corner, 0] - vertices[v, 0]
                dy = triangles[incident_prims[i], corner, 1] - vertices[v, 1]
                dz = triangles[incident_prims[i], corner, 2] - vertices[v, 2]
                for j in range(n_planes, n_planes + found):
                    convex &= planes[j, 0] * dx + planes[j, 1] * dy + planes[j, 2] * dz <= epsilon
        if not convex:
            continue  # not convex here: the half-space argument does not hold
        for j in range(n_planes, n_planes + found):
            length = np.sqrt(planes[j, 0] ** 2 + planes[j, 1] ** 2 + planes[j, 2] ** 2)
            planes[j, 0], planes[j, 1], planes[j, 2] = planes[j, 0] / length, planes[j, 1] / length, planes[j, 2] / length
        rows[v] = n_rows
        n_rows += 1
        n_planes += found
        offsets[n_rows] = n_planes
    return planes[:n_planes].copy(), offsets[:n_rows + 1].copy(), rows
