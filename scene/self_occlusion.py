"""Segments a target blocks by itself, known without casting a ray.

Let p be a vertex of a closed, outward-oriented target mesh where the surface is convex (every
neighbouring vertex lies on or behind each incident triangle's plane), and let the camera c lie
strictly behind every incident plane: n_i . (c - p) < -tol for all i. Near p the solid is the
intersection of the incident half-spaces, so the segment arrives at p from inside the solid; c is
outside it (candidates are feasible), so the open segment crosses the surface at some q != p. The
line meets each incident plane only at p, so q lies on a triangle not incident to p: the segment is
blocked, exactly as a ray cast would find it (SPEC 3.3), only without the ray.
"""
from __future__ import annotations

import numpy as np

from scene import segment_kernels
from scene.model import SceneModel
from scene.types import BoolArray, FloatArray, IntArray

CONVEX_TOLERANCE = 1e-9
"""Relative to the scene's diagonal: a neighbour this close to a plane counts as on it."""
MARGIN = 1e-4
"""Relative to the scene's diagonal: how far behind every incident plane a camera must be. Any margin
> 0 makes the argument exact; this one stays far above float32 rounding of centred coordinates, and
the few segments within it of a plane are ray cast."""


class SelfOcclusion:
    def __init__(self, scene: SceneModel):
        self.origin = scene.centre
        self.margin = np.float32(MARGIN * max(scene.diagonal, 1e-9))
        normals, offsets, rows = _convex_vertex_planes(scene)
        points = _plane_points(scene, offsets, rows) - self.origin
        self._row_of = rows
        """(V,) int: each target vertex's row among the eligible ones, -1 if it is not eligible."""
        self._offsets = offsets
        self._normals = normals.astype(np.float32)
        self._heights = np.einsum("kd,kd->k", normals, points).astype(np.float32)

    def behind(self, cameras: FloatArray, camera_index: IntArray, vertex_ids: IntArray) -> BoolArray:
        """(n,) bool: segment ``cameras[camera_index[k]] -> vertex_ids[k]`` is blocked by its own target.

        cameras : (m, 3) float, metres; camera_index, vertex_ids : (n,) int
        """
        centred = (np.asarray(cameras, dtype=np.float64).reshape(-1, 3) - self.origin).astype(np.float32)
        return segment_kernels.behind(centred, np.asarray(camera_index, dtype=np.int64),
                                      np.asarray(vertex_ids, dtype=np.int64), self._row_of, self._offsets,
                                      self._normals, self._heights, self.margin)


def _closed_target_objects(scene: SceneModel) -> np.ndarray:
    """(objects,) bool: target objects that are closed and outward-oriented solids."""
    return np.array([obj.is_target and obj.mesh.is_watertight and obj.mesh.is_winding_consistent
                     and obj.mesh.volume > 0 for obj in scene.objects], dtype=bool)


def _convex_vertex_planes(scene: SceneModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, 3) distinct incident unit normals of the eligible vertices, (E + 1,) offsets into them, and
    (V,) each target vertex's eligible row or -1 (compiled: a Python loop took 4.9 s at 42k vertices)."""
    return segment_kernels.convex_vertex_planes(
        scene.targets.vertices, scene.incident_offsets, scene.incident_prims, scene.triangle_object.astype(np.int64),
        _closed_target_objects(scene), scene.triangle_normals, scene.triangles,
        CONVEX_TOLERANCE * max(scene.diagonal, 1e-9))


def _plane_points(scene: SceneModel, offsets: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(K, 3): the vertex each plane of ``_convex_vertex_planes`` passes through."""
    eligible = np.flatnonzero(rows >= 0)
    return np.repeat(scene.targets.vertices[eligible], np.diff(offsets), axis=0)
