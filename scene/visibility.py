"""Bounded segment occlusion tests with Embree (SPEC 3.3).

A target vertex p is visible from r0 iff the open segment r0 -> p meets no
scene triangle other than those incident to p. Each segment is cast from the
camera as an Embree ``INTERSECT`` query with ``tfar = |p - r0| - 2 tol``,
tol = 1e-6 of the scene diagonal: no hit means visible, a closest hit on a
triangle not incident to p means blocked. A closest hit on a triangle
incident to p (a ray grazing it, in or near its plane with float32 rounding)
is skipped: the ray continues just behind it, so incident triangles never
occlude. trimesh's ``intersects_any`` is unbounded and so answers a
different question.

Segments a closed target blocks by itself are answered without a ray
(scene/self_occlusion.py); the per-segment loops are compiled
(scene/segment_kernels.py), and large batches are split over threads.

Coordinates are shifted to the scene's centre in float64 before the cast to
Embree's float32, so translating the whole scene (cameras included) does not
change any answer.
"""
from __future__ import annotations

import numpy as np
from embreex import mesh_construction, rtcore_scene

from scene import segment_kernels, threads
from scene.model import SceneModel
from scene.self_occlusion import SelfOcclusion
from scene.types import BoolArray, FloatArray, IntArray

RELATIVE_TOLERANCE = 1e-6
MAX_GRAZING_STEPS = 8
BLOCKED, GRAZING = 1, 2
"""What segment_kernels.incident_hits says of a ray's closest hit."""
PARALLEL_MIN = 100_000
"""Segments below which one thread does the whole batch (splitting costs more than it saves)."""


class RayScene:
    """Triangles (T, 3, 3) in Embree, shifted by ``-origin`` in float64 before Embree's float32, in robust
    (watertight) mode: the fast mode lets rays through shared edges (seen on an icosphere)."""

    def __init__(self, triangles: FloatArray, origin: FloatArray):
        self.origin = np.asarray(origin, dtype=np.float64)
        self.embree = rtcore_scene.EmbreeScene(robust=True)
        self._mesh = mesh_construction.TriangleMesh(self.embree, (triangles - self.origin).astype(np.float32))

    @classmethod
    def of(cls, scene: SceneModel) -> "RayScene":
        """Every triangle of ``scene``, centred on the scene."""
        return cls(scene.triangles, scene.centre)

    def first_hits(self, origin: FloatArray, directions: FloatArray, limits: FloatArray | None = None) -> dict:
        """Embree's closest hit (``primID`` (k,), -1 for none, and ``tfar`` (k,)) of rays from ``origin``
        (3,) along unit ``directions`` (k, 3), up to ``limits`` (k,) when given."""
        origins = np.broadcast_to((np.asarray(origin, dtype=np.float64) - self.origin).astype(np.float32), directions.shape)
        extra = {} if limits is None else {"dists": np.asarray(limits, dtype=np.float32)}
        return self.embree.run(np.ascontiguousarray(origins), directions.astype(np.float32), query="INTERSECT",
                               output=1, **extra)

    def clear(self, origin: FloatArray, points: FloatArray, short: float) -> BoolArray:
        """(k,) bool: the segment from ``origin`` (3,) to each point (k, 3), stopped ``short`` before the
        point, meets no triangle (a segment no longer than ``short`` is clear)."""
        delta = points - origin
        length = np.linalg.norm(delta, axis=1)
        direction = (delta / np.maximum(length, 1e-30)[:, None]).astype(np.float32)
        tfar = length - short
        origins = np.repeat((np.asarray(origin, dtype=np.float64) - self.origin)[None], len(points), axis=0)
        blocked = self.embree.run(origins.astype(np.float32), direction, dists=np.maximum(tfar, 0).astype(np.float32),
                                  query="OCCLUDED")
        return (np.asarray(blocked) < 0) | (tfar <= 0)


class SegmentOccluder:
    """Answers "is the segment camera -> target vertex blocked?" in batches."""

    def __init__(self, scene: SceneModel, frame: tuple[FloatArray, float] | None = None):
        """``frame``: the float32 frame's origin (3,) and the diagonal tolerances scale with, metres;
        default the scene's centre and diagonal (scene/revision.py keeps the first revision's)."""
        origin, diagonal = frame if frame is not None else (scene.centre, scene.diagonal)
        self._rays = RayScene(scene.triangles, origin)
        self._embree, self.origin = self._rays.embree, self._rays.origin
        self.tolerance = RELATIVE_TOLERANCE * max(diagonal, 1e-9)
        self._corner_targets = _corner_targets(scene)
        self._vertices32 = (scene.targets.vertices - self.origin).astype(np.float32)
        self._self_occlusion = SelfOcclusion(scene)

    def occluded(self, cameras: FloatArray, camera_index: IntArray, vertex_ids: IntArray) -> BoolArray:
        """(n,) bool: segment ``cameras[camera_index[k]] -> target vertex vertex_ids[k]`` is blocked.

        cameras : (m, 3) float, metres, camera centres
        camera_index : (n,) int, into ``cameras``
        vertex_ids : (n,) int, target-set vertex ids
        """
        parts = threads.map_ranges(lambda start, stop: self._occluded(cameras, camera_index[start:stop],
                                                                      vertex_ids[start:stop]),
                                   len(vertex_ids), PARALLEL_MIN)
        return np.concatenate(parts)

    def _occluded(self, cameras: FloatArray, camera_index: IntArray, vertex_ids: IntArray) -> BoolArray:
        blocked = self._self_occlusion.behind(cameras, camera_index, vertex_ids)
        # centred in float64, then float32 like Embree: a shift of the whole scene changes nothing
        camera32 = (np.asarray(cameras, dtype=np.float64) - self.origin).astype(np.float32)
        vertex_ids = np.asarray(vertex_ids, dtype=np.int64)
        origins, direction, tfar, which = segment_kernels.rays(
            camera32, np.asarray(camera_index, dtype=np.int64), self._vertices32, vertex_ids, blocked,
            np.float32(self.tolerance))
        # the closest hits first (their ids only: cheap); the few grazing ones are followed one by one
        prim = self._embree.run(origins, direction, dists=tfar, query="INTERSECT")
        grazing = segment_kernels.hits_of_rays(prim, which, vertex_ids, self._corner_targets, blocked)
        if len(grazing):
            rays = which[grazing]
            blocked[rays] = self._follow(origins[grazing], direction[grazing], tfar[grazing], vertex_ids[rays])
        return blocked

    def _follow(self, origins, direction, tfar, vertex_ids) -> BoolArray:
        """(g,) bool for rays whose closest hit is a triangle incident to their vertex: each continues just
        behind the incident triangle it touched until it reaches its end (visible) or another triangle."""
        blocked = np.zeros(len(origins), dtype=bool)
        pending = np.arange(len(origins))
        for _ in range(MAX_GRAZING_STEPS):
            if len(pending) == 0:
                break
            found = self._embree.run(origins[pending], direction[pending], dists=tfar[pending], query="INTERSECT", output=1)
            kind = segment_kernels.incident_hits(found["primID"].astype(np.int64), vertex_ids[pending], self._corner_targets)
            blocked[pending[kind == BLOCKED]] = True
            incident = kind == GRAZING
            step = found["tfar"][incident] + np.float32(self.tolerance)
            pending = pending[incident]
            origins[pending] = origins[pending] + direction[pending] * step[:, None]
            tfar[pending] = tfar[pending] - step
            pending = pending[tfar[pending] > 0]
        blocked[pending] = True  # still grazing after many steps: treat as blocked, deterministically
        return blocked


def _corner_targets(scene: SceneModel) -> np.ndarray:
    """(N, 3) int: for each scene triangle, the target vertex id of each corner (-1: not a target vertex)."""
    counts = np.diff(scene.incident_offsets)
    vertex = np.repeat(np.arange(len(counts)), counts)
    prim = scene.incident_prims
    order = np.lexsort((vertex, prim))
    vertex, prim = vertex[order], prim[order]
    first = np.searchsorted(prim, prim)  # a prim's pairs are adjacent: slot = rank among them
    corners = np.full((len(scene.triangles), 3), -1, dtype=np.int64)
    corners[prim, np.arange(len(prim)) - first] = vertex
    return corners
