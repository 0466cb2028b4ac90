"""What a searcher knows of the room: sensed spheres (seed section 5) and the solidity of cubes (7.2).

A searcher never sees the meshes. At each position it pings the laser at the centre of every patch
of the tessellation (eq 24); the ranges make the sensed sphere, and the cubes around the points hit
are registered as solid. A cube is examinable from a position if its centre lies within the range
of its patch; a straight path is open if it passes no solid cube.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scene.visibility import RayScene
from search.belief import CubeGrid
from search.sphere import Tessellation, unit_vectors


@dataclass(frozen=True)
class SensedSphere:
    origin: np.ndarray
    """(3,) float, camera centre."""
    radii: np.ndarray
    """(P,) float, laser range of each patch."""
    tessellation: Tessellation

    @staticmethod
    def directions(tessellation: Tessellation) -> np.ndarray:
        """(P, 3) float: the unit vectors the laser is pinged along."""
        return unit_vectors(*tessellation.centres())

    def examinable(self, points: np.ndarray) -> np.ndarray:
        """(k,) bool: each point (k, 3) lies nearer than the range of its patch (the camera centre itself does not)."""
        offsets = points - self.origin
        distance = np.linalg.norm(offsets, axis=1)
        inside = distance > 0
        patch = self.tessellation.patch_of(np.where(inside[:, None], offsets, 1.0))
        return inside & (distance < self.radii[patch])

    def hit_points(self) -> np.ndarray:
        """(P, 3) float: where each laser ping ended."""
        return self.origin + self.directions(self.tessellation) * self.radii[:, None]


class Solidity:
    """Cubes registered solid so far (7.2: once solid, a cube stays solid)."""

    def __init__(self, grid: CubeGrid):
        self.grid = grid
        self.solid = np.zeros(grid.n, dtype=bool)

    def register(self, sphere: SensedSphere) -> None:
        """The cube a quarter cube beyond each point hit is solid: a point on a cube's face belongs to the
        cube behind it, and a range rounded to float32 still lands there. Hits on the region's boundary
        (floor, walls) fall outside and register nothing."""
        directions = SensedSphere.directions(sphere.tessellation)
        beyond = sphere.hit_points() + directions * (0.25 * float(self.grid.edge.min()))
        cubes = self.grid.index_of(beyond)
        self.solid[cubes[cubes >= 0]] = True

    def path_open(self, start: np.ndarray, ends: np.ndarray, body_radius: float, top: float) -> np.ndarray:
        """(k,) bool: the platform (a vertical cylinder of ``body_radius`` up to height ``top``) can drive
        straight from ``start`` (2,) to each of ``ends`` (k, 2) without touching a solid cube."""
        centres = self.grid.centres()[self.solid]
        centres = centres[centres[:, 2] - self.grid.edge[2] / 2 < top]
        if len(centres) == 0:
            return np.ones(len(ends), dtype=bool)
        reach = body_radius + float(np.linalg.norm(self.grid.edge[:2])) / 2
        path = ends - start  # (k, 2)
        length2 = np.maximum(np.einsum("kd,kd->k", path, path), 1e-30)
        rel = centres[None, :, :2] - start  # (1, s, 2)
        along = np.clip(np.einsum("ksd,kd->ks", np.broadcast_to(rel, (len(ends),) + rel.shape[1:]), path) / length2[:, None], 0, 1)
        nearest = start + along[..., None] * path[:, None, :]
        gap2 = np.einsum("ksd,ksd->ks", centres[None, :, :2] - nearest, centres[None, :, :2] - nearest)
        return ~np.any(gap2 < reach ** 2, axis=1)


_BOX_CORNERS = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
_BOX_FACES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                       [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])


def box_triangles(centres: np.ndarray, edge: np.ndarray) -> np.ndarray:
    """(12 k, 3, 3) float: the triangles of axis-aligned boxes of size ``edge`` (3,) at ``centres`` (k, 3)."""
    corners = centres[:, None, :] + _BOX_CORNERS[None] * edge  # (k, 8, 3)
    return corners[:, _BOX_FACES].reshape(-1, 3, 3)


class SolidOccluder:
    """Line of sight through the cubes registered solid so far (the searcher's idea of occlusion
    at a position it has not sensed yet)."""

    def __init__(self, solidity: Solidity):
        self.grid = solidity.grid
        centres = self.grid.centres()[solidity.solid]
        self._rays = None
        if len(centres):
            self._rays = RayScene(box_triangles(centres, self.grid.edge),
                                  self.grid.low + self.grid.edge * np.asarray(self.grid.shape) / 2)

    def clear(self, origin: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(m,) bool: no solid cube lies between ``origin`` (3,) and each point (m, 3), the point's own
        cube excepted (the segment stops half a cube short)."""
        if self._rays is None or len(points) == 0:
            return np.ones(len(points), dtype=bool)
        return self._rays.clear(origin, points, float(np.linalg.norm(self.grid.edge)) / 2)
