"""Bounded segment occlusion tests with Embree (SPEC 3.3).

A target vertex p is visible from r0 iff the open segment r0 -> p meets no
scene triangle other than those incident to p. Each segment is cast from the
camera (coherent origins) as an Embree ``OCCLUDED`` query with
``tfar = |p - r0| - 2 tol``, tol = 1e-6 of the scene diagonal. trimesh's
``intersects_any`` is unbounded and so answers a different question.

A ray can only hit a triangle incident to p away from p when it runs in that
triangle's plane (a grazing ray); those hits are found with ``INTERSECT`` and
the ray continues behind them, so incident triangles never occlude.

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


class SegmentOccluder:
    """Answers "is the segment camera -> target vertex blocked?" in batches."""

    def __init__(self, scene: SceneModel):
        low, high = scene.bounds
        self.origin = (low + high) / 2.0
        self.tolerance = RELATIVE_TOLERANCE * max(scene.diagonal, 1e-9)
        self._embree = rtcore_scene.EmbreeScene(robust=True)
        triangles = (scene.triangles - self.origin).astype(np.float32)
        self._mesh = mesh_construction.TriangleMesh(self._embree, triangles)
        # (vertex, prim) pairs that may be ignored, as sorted int64 keys
        n_prims = len(scene.triangles)
        counts = np.diff(scene.incident_offsets)
        vertices = np.repeat(np.arange(len(counts)), counts)
        self._n_prims = n_prims
        self._incident_keys = np.sort(vertices * n_prims + scene.incident_prims)

    def _is_incident(self, vertex: IntArray, prim: IntArray) -> BoolArray:
        keys = vertex.astype(np.int64) * self._n_prims + prim.astype(np.int64)
        where = np.searchsorted(self._incident_keys, keys)
        where = np.minimum(where, len(self._incident_keys) - 1)
        return self._incident_keys[where] == keys

    def occluded(self, cameras: FloatArray, points: FloatArray, vertex_ids: IntArray) -> BoolArray:
        """(n,) bool: segment ``cameras[k] -> points[k]`` is blocked.

        cameras : (n, 3) float, metres, camera centres
        points : (n, 3) float, metres, target vertex positions
        vertex_ids : (n,) int, target-set vertex id of each point
        """
        start = cameras - self.origin
        delta = points - cameras
        length = np.linalg.norm(delta, axis=1)
        direction = delta / np.maximum(length, 1e-300)[:, None]
        origins = (start + self.tolerance * direction).astype(np.float32)
        directions = direction.astype(np.float32)
        tfar = (length - 2.0 * self.tolerance).astype(np.float32)
        blocked = np.zeros(len(cameras), dtype=bool)
        live = tfar > 0
        hits = self._embree.run(origins[live], directions[live], dists=tfar[live], query="OCCLUDED") >= 0
        pending = np.flatnonzero(live)[hits]
        for _ in range(MAX_GRAZING_STEPS):
            if len(pending) == 0:
                break
            found = self._embree.run(origins[pending], directions[pending], dists=tfar[pending], query="INTERSECT", output=1)
            prim = found["primID"].astype(np.int64)
            grazing = (prim >= 0) & self._is_incident(vertex_ids[pending], prim)
            blocked[pending[(prim >= 0) & ~grazing]] = True
            # continue grazing rays just behind the incident triangle they touched
            pending = pending[grazing]
            step = found["tfar"][grazing] + np.float32(self.tolerance)
            origins[pending] = origins[pending] + directions[pending] * step[:, None]
            tfar[pending] = tfar[pending] - step
            pending = pending[tfar[pending] > 0]
        blocked[pending] = True  # still grazing after many steps: treat as blocked, deterministically
        return blocked
