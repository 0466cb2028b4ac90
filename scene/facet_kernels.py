"""Compiled per-edge and per-facet loops of the feature table (numba): edge
image lengths (eq 3.13), facet orientation (SPEC 3.5) and the inspected facets, one pass each instead
of numpy temporaries of (candidates, targets, edges, 3). The arithmetic is scene/features.py's numpy,
term for term: lengths as numpy's norm sums them, (x0^2 + x1^2) + x2^2, and dot products in the order
numpy's einsum takes them, (x0 y0 + x2 y2) + x1 y1 (measured: the other orders differ in the last bit
for a third to a half of the values), so that every bundled scenario's table is the same to the bit.
"""
from __future__ import annotations

import numba
import numpy as np

KERNEL = dict(nogil=True, cache=True, boundscheck=False, error_model="numpy")
"""Serial kernels: scene/features.py runs them on parts of a chunk of candidates in scene/threads.py's
workers."""


@numba.njit(**KERNEL)
def _edge_units(vertices: np.ndarray, edges: np.ndarray):
    """Lengths (E,) and unit directions (E, 3) of the edges, once for every candidate."""
    n_edges = len(edges)
    lengths = np.empty(n_edges)
    units = np.empty((n_edges, 3))
    for e in range(n_edges):
        a, b = edges[e, 0], edges[e, 1]
        ex, ey, ez = vertices[b, 0] - vertices[a, 0], vertices[b, 1] - vertices[a, 1], vertices[b, 2] - vertices[a, 2]
        lengths[e] = np.sqrt(ex * ex + ey * ey + ez * ez)
        units[e, 0], units[e, 1], units[e, 2] = ex / lengths[e], ey / lengths[e], ez / lengths[e]
    return lengths, units


@numba.njit(**KERNEL)
def _resolved_rows(vertices, edges, r0, look, depth, image_distance, min_image_length, good, masked):
    """resolved_edges, for every (candidate, aim, edge), or (``masked``) only where ``good`` holds at both
    ends (False elsewhere): the same arithmetic wherever it is computed."""
    m, n_targets, n_edges = len(r0), look.shape[1], len(edges)
    lengths, units = _edge_units(vertices, edges)
    out = np.zeros((m, n_targets, n_edges), dtype=np.bool_)
    for c in numba.prange(m):
        for e in range(n_edges):
            a, b = edges[e, 0], edges[e, 1]
            ux, uy, uz = units[e, 0], units[e, 1], units[e, 2]
            wx, wy, wz = r0[c, 0] - vertices[a, 0], r0[c, 1] - vertices[a, 1], r0[c, 2] - vertices[a, 2]
            cx, cy, cz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
            squared = (cx * cx + cz * cz) + cy * cy
            for t in range(n_targets):
                if masked and not (good[c, t, a] and good[c, t, b]):
                    continue
                za, zb = depth[c, t, a], depth[c, t, b]
                if not (za > 0 and zb > 0):
                    continue
                along = (cx * look[c, t, 0] + cz * look[c, t, 2]) + cy * look[c, t, 1]
                perpendicular = np.sqrt(max(squared - along ** 2, 0.0))
                out[c, t, e] = image_distance * lengths[e] * perpendicular / (za * zb) >= min_image_length
    return out


def resolved_edges(vertices: np.ndarray, edges: np.ndarray, r0: np.ndarray, look: np.ndarray, depth: np.ndarray,
                   image_distance: float, min_image_length: float) -> np.ndarray:
    """(m, T, E) bool: both end depths positive and the edge's image d l |v x (e x (r0 - A))| / (z_A z_B)
    at least ``min_image_length`` (metres on the sensor).

    vertices : (V, 3) float64; edges : (E, 2) int64; r0 : (m, 3); look : (m, T, 3) unit viewing
    directions; depth : (m, T, V) vertex depths along ``look``
    """
    return _resolved_rows(vertices, edges, r0, look, depth, image_distance, min_image_length,
                          np.zeros((1, 1, 1), dtype=np.bool_), False)


def resolved_edges_between(vertices: np.ndarray, edges: np.ndarray, r0: np.ndarray, look: np.ndarray,
                           depth: np.ndarray, image_distance: float, min_image_length: float,
                           good: np.ndarray) -> np.ndarray:
    """resolved_edges where ``good`` (m, T, V) bool holds at both ends, False elsewhere: all an inspected
    facet reads (its corners are good), at the cost of the few good pairs (~3% of a plant camera's
    aims and vertices: the rest of the dense pass was two fifths of a 10,000-camera plant's tables)."""
    return _resolved_rows(vertices, edges, r0, look, depth, image_distance, min_image_length, good, True)


@numba.njit(**KERNEL)
def oriented_facets(vertices: np.ndarray, faces: np.ndarray, normals: np.ndarray, r0: np.ndarray,
                    min_cosine: float) -> np.ndarray:
    """(m, F) bool: unit(r0 - P) . n >= ``min_cosine`` at each corner P of each facet.

    vertices : (V, 3); faces : (F, 3) int64; normals : (F, 3) outward unit normals; r0 : (m, 3)
    """
    m, n_faces, n_vertices = len(r0), len(faces), len(vertices)
    out = np.zeros((m, n_faces), dtype=np.bool_)
    for c in numba.prange(m):
        to_camera = np.empty((n_vertices, 3))  # unit(r0 - P) of every vertex, as numpy's does it
        for p in range(n_vertices):
            tx, ty, tz = r0[c, 0] - vertices[p, 0], r0[c, 1] - vertices[p, 1], r0[c, 2] - vertices[p, 2]
            norm = max(np.sqrt(tx * tx + ty * ty + tz * tz), 1e-300)
            to_camera[p, 0], to_camera[p, 1], to_camera[p, 2] = tx / norm, ty / norm, tz / norm
        for f in range(n_faces):
            facing = True
            for corner in range(3):
                p = faces[f, corner]
                facing &= ((to_camera[p, 0] * normals[f, 0] + to_camera[p, 2] * normals[f, 2])
                           + to_camera[p, 1] * normals[f, 1] >= min_cosine)
            out[c, f] = facing
    return out


@numba.njit(**KERNEL)
def inspected_facets(faces: np.ndarray, face_edges: np.ndarray, good_vertex: np.ndarray, resolved: np.ndarray,
                     oriented: np.ndarray) -> np.ndarray:
    """(m, T, F) bool: every corner visible and in focus (``good_vertex`` (m, T, V)), every edge resolved
    (``resolved`` (m, T, E)) and the facet oriented (``oriented`` (m, F))."""
    m, n_targets, n_faces = good_vertex.shape[0], good_vertex.shape[1], len(faces)
    out = np.zeros((m, n_targets, n_faces), dtype=np.bool_)
    for c in numba.prange(m):
        for t in range(n_targets):
            for f in range(n_faces):
                out[c, t, f] = (oriented[c, f]
                                and good_vertex[c, t, faces[f, 0]] and good_vertex[c, t, faces[f, 1]]
                                and good_vertex[c, t, faces[f, 2]]
                                and resolved[c, t, face_edges[f, 0]] and resolved[c, t, face_edges[f, 1]]
                                and resolved[c, t, face_edges[f, 2]])
    return out


@numba.njit(**KERNEL)
def view_geometry(vertices: np.ndarray, centroids: np.ndarray, r0: np.ndarray, cos_half: float, near: float,
                  far: float):
    """Viewing directions (m, T, 3), vertex depths along them (m, T, V), in-view bits (SPEC 3.2: within
    the cone of half angle acos(``cos_half``), in front) and in-focus bits (``near`` <= depth <= ``far``).

    vertices : (V, 3); centroids : (T, 3) the look-at points; r0 : (m, 3) camera centres, metres
    """
    m, n_targets, n_vertices = len(r0), len(centroids), len(vertices)
    look = np.empty((m, n_targets, 3))
    depth = np.empty((m, n_targets, n_vertices))
    in_view = np.zeros((m, n_targets, n_vertices), dtype=np.bool_)
    in_focus = np.zeros((m, n_targets, n_vertices), dtype=np.bool_)
    for c in numba.prange(m):
        for t in range(n_targets):
            lx, ly, lz = centroids[t, 0] - r0[c, 0], centroids[t, 1] - r0[c, 1], centroids[t, 2] - r0[c, 2]
            norm = np.sqrt(lx * lx + ly * ly + lz * lz)
            look[c, t, 0], look[c, t, 1], look[c, t, 2] = lx / norm, ly / norm, lz / norm
        for v in range(n_vertices):
            rx, ry, rz = vertices[v, 0] - r0[c, 0], vertices[v, 1] - r0[c, 1], vertices[v, 2] - r0[c, 2]
            distance = np.sqrt(rx * rx + ry * ry + rz * rz)
            for t in range(n_targets):
                z = (rx * look[c, t, 0] + rz * look[c, t, 2]) + ry * look[c, t, 1]
                depth[c, t, v] = z
                in_view[c, t, v] = z > 0 and z >= distance * cos_half - 1e-12
                in_focus[c, t, v] = near <= z <= far
    return look, depth, in_view, in_focus
