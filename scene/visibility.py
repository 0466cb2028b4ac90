"""Bounded segment occlusion tests with Embree (SPEC 3.3).

A target vertex p is visible from r0 iff the open segment r0 -> p meets no
scene triangle other than those incident to p. Each segment is cast from the
camera (coherent origins) as an Embree ``OCCLUDED`` query with
``tfar = |p - r0| - 2 tol``, tol = 1e-6 of the scene diagonal. trimesh's
``intersects_any`` is unbounded and so answers a different question.

A ray can only hit a triangle incident to p away from p when it runs in (or,
with float32 rounding, close to) that triangle's plane. Only rays within
``GRAZING_SINE`` of an incident plane are re-examined with ``INTERSECT``: hits
on incident triangles are skipped and the ray continues behind them, so
incident triangles never occlude. Every other ray takes the plain
``OCCLUDED`` answer.

Coordinates are shifted to the scene's centre in float64 before the cast to
Embree's float32, so translating the whole scene (cameras included) does not
change any answer.
"""
from __future__ import annotations

import numpy as np
from embreex import mesh_construction, rtcore_scene

from scene.model import SceneModel
from scene.types import BoolArray, FloatArray, IntArray

RELATIVE_TOLERANCE = 1e-6
MAX_GRAZING_STEPS = 8
GRAZING_SINE = 0.05
"""Rays closer than ~3 deg to an incident triangle's plane are re-examined: at that angle float32
rounding of the plane hit (~1e-7 m) stays within the 2 tol end margin."""


def centred_embree(scene: SceneModel):
    """(Embree scene, its mesh, origin (3,) float): every scene triangle, shifted by ``-origin`` (the scene's
    centre) before Embree's float32, in robust (watertight) mode: the fast mode lets rays through shared
    edges (seen on an icosphere). Keep the mesh alive as long as the scene."""
    low, high = scene.bounds
    origin = (low + high) / 2.0
    embree = rtcore_scene.EmbreeScene(robust=True)
    mesh = mesh_construction.TriangleMesh(embree, (scene.triangles - origin).astype(np.float32))
    return embree, mesh, origin


class SegmentOccluder:
    """Answers "is the segment camera -> target vertex blocked?" in batches."""

    def __init__(self, scene: SceneModel):
        self._embree, self._mesh, self.origin = centred_embree(scene)
        self.tolerance = RELATIVE_TOLERANCE * max(scene.diagonal, 1e-9)
        # (vertex, prim) pairs that may be ignored, as sorted int64 keys
        n_prims = len(scene.triangles)
        counts = np.diff(scene.incident_offsets)
        vertices = np.repeat(np.arange(len(counts)), counts)
        self._n_prims = n_prims
        self._incident_keys = np.sort(vertices * n_prims + scene.incident_prims)
        self._incident_normals = _padded_incident_normals(scene)
        self._vertices32 = (scene.targets.vertices - self.origin).astype(np.float32)

    def _is_incident(self, vertex: IntArray, prim: IntArray) -> BoolArray:
        keys = vertex.astype(np.int64) * self._n_prims + prim.astype(np.int64)
        where = np.searchsorted(self._incident_keys, keys)
        where = np.minimum(where, len(self._incident_keys) - 1)
        return self._incident_keys[where] == keys

    def occluded(self, cameras: FloatArray, camera_index: IntArray, vertex_ids: IntArray) -> BoolArray:
        """(n,) bool: segment ``cameras[camera_index[k]] -> target vertex vertex_ids[k]`` is blocked.

        cameras : (m, 3) float, metres, camera centres
        camera_index : (n,) int, into ``cameras``
        vertex_ids : (n,) int, target-set vertex ids
        """
        # centred in float64, then float32 like Embree: a shift of the whole scene changes nothing
        camera32 = (np.asarray(cameras, dtype=np.float64) - self.origin).astype(np.float32)[camera_index]
        delta = self._vertices32[vertex_ids] - camera32
        length = np.sqrt(np.einsum("nk,nk->n", delta, delta))
        direction = delta / np.maximum(length, np.float32(1e-30))[:, None]
        tolerance = np.float32(self.tolerance)
        origins = camera32 + tolerance * direction
        tfar = length - 2 * tolerance
        blocked = np.zeros(len(vertex_ids), dtype=bool)
        live = np.flatnonzero(tfar > 0)  # a vertex at the camera centre cannot be blocked
        if len(live) < len(tfar):
            origins, direction, tfar, vertex_ids = origins[live], direction[live], tfar[live], vertex_ids[live]
        # from here on indices are positions among the live segments
        hit = np.zeros(len(live), dtype=bool)
        pending = np.flatnonzero(self._embree.run(origins, direction, dists=tfar, query="OCCLUDED") >= 0)
        normals, ray = self._incident_normals[vertex_ids[pending]], direction[pending][:, None, :]
        sines = np.abs(normals[..., 0] * ray[..., 0] + normals[..., 1] * ray[..., 1] + normals[..., 2] * ray[..., 2])
        near_plane = sines.min(axis=1) < GRAZING_SINE
        hit[pending[~near_plane]] = True
        pending = pending[near_plane]
        for _ in range(MAX_GRAZING_STEPS):
            if len(pending) == 0:
                break
            found = self._embree.run(origins[pending], direction[pending], dists=tfar[pending], query="INTERSECT", output=1)
            prim = found["primID"].astype(np.int64)
            grazing = (prim >= 0) & self._is_incident(vertex_ids[pending], prim)
            hit[pending[(prim >= 0) & ~grazing]] = True
            # continue grazing rays just behind the incident triangle they touched
            pending = pending[grazing]
            step = found["tfar"][grazing] + tolerance
            origins[pending] = origins[pending] + direction[pending] * step[:, None]
            tfar[pending] = tfar[pending] - step
            pending = pending[tfar[pending] > 0]
        hit[pending] = True  # still grazing after many steps: treat as blocked, deterministically
        blocked[live] = hit
        return blocked


def _padded_incident_normals(scene: SceneModel) -> np.ndarray:
    """(V, D, 3) float32: the distinct unit normals of the triangles incident to each target vertex.

    Rows are padded by repeating a normal; D is the largest number of distinct normals (3 at a box
    corner, 1 inside a flat face), which keeps the grazing test cheap.
    """
    normals = scene.triangle_normals
    counts = np.diff(scene.incident_offsets)
    vertex = np.repeat(np.arange(len(counts)), counts)
    keys = np.column_stack([vertex, np.round(normals[scene.incident_prims], 6)])
    distinct = np.unique(keys, axis=0)  # sorted by vertex first
    per_vertex = np.bincount(distinct[:, 0].astype(np.int64), minlength=len(counts))
    offsets = np.concatenate([[0], np.cumsum(per_vertex)])
    degree = max(int(per_vertex.max(initial=1)), 1)
    slot = np.minimum(np.arange(degree)[None, :], np.maximum(per_vertex[:, None] - 1, 0))
    rows = np.minimum(offsets[:-1, None] + slot, len(distinct) - 1)
    padded = distinct[rows, 1:]
    return (padded / np.linalg.norm(padded, axis=2, keepdims=True)).astype(np.float32)
