"""The true search world, known to the scene server only: the room's meshes and the target's position.

It answers what a real robot's sensors would: laser ranges along directions (the sensed sphere,
seed section 5), which points a camera position sees without occlusion, and whether a look
detects the target (drawn from b at the true target's cube with the seeded RNG).
"""
from __future__ import annotations

import copy

import numpy as np
import trimesh

from scene.loading import read_scene_file
from scene.model import clean_mesh, world_from_scene
from scene.scenario import Scenario
from scene.visibility import RayScene
from search.belief import CubeGrid
from search.detection import AngleSize, detection_values
from scene.search_spec import SearchSpec

RELATIVE_TOLERANCE = 1e-6


def load_meshes(scenario: Scenario) -> dict[str, trimesh.Trimesh]:
    """The scenario's scene objects by name, cleaned and transformed to world coordinates."""
    world_from_file = world_from_scene(scenario.spec.scene.transform)
    return {obj.name: clean_mesh(obj, world_from_file) for obj in read_scene_file(scenario.scene_path)}


def load_triangles(scenario: Scenario, meshes: dict[str, trimesh.Trimesh] | None = None) -> np.ndarray:
    """(T, 3, 3) float: every triangle of the scenario's scene (of ``meshes`` when already loaded)."""
    meshes = load_meshes(scenario) if meshes is None else meshes
    return np.concatenate([mesh.triangles for mesh in meshes.values() if len(mesh.faces)], axis=0)


class SearchWorld:
    def __init__(self, spec: SearchSpec, triangles: np.ndarray, seed: int):
        self.spec, self.seed = spec, seed
        self.grid = CubeGrid.of(spec)
        self.low, self.high = np.asarray(spec.region.min, float), np.asarray(spec.region.max, float)
        self._rays = RayScene(triangles, (self.low + self.high) / 2)
        self.tolerance = RELATIVE_TOLERANCE * float(np.linalg.norm(self.high - self.low))
        target = self.grid.index_of(np.asarray([spec.target_true]))[0]
        self.target_cube = int(target)
        self.target_centre = self.grid.centres()[self.target_cube]

    def to_boundary(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(k,) float: distance from ``origin`` (inside the region) to the region's boundary along each unit direction."""
        with np.errstate(divide="ignore", invalid="ignore"):
            far = np.where(directions > 0, (self.high - origin) / directions,
                           np.where(directions < 0, (self.low - origin) / directions, np.inf))
        return far.min(axis=1)

    def laser(self, origin: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(k,) float: range along each unit direction (k, 3) to the first surface, at most to the region's boundary."""
        limit = self.to_boundary(origin, directions)
        found = self._rays.first_hits(origin, directions, limit)
        hit = found["primID"] >= 0
        return np.where(hit, np.minimum(found["tfar"].astype(np.float64), limit), limit)

    def sees(self, origin: np.ndarray, points: np.ndarray) -> np.ndarray:
        """(k,) bool: the open segment from ``origin`` to each point (k, 3) meets no surface."""
        return self._rays.clear(origin, points, self.tolerance)

    def true_b(self, origin: np.ndarray, pan: float, tilt: float, size: AngleSize) -> float:
        """b at the true target's cube centre for a look, with the real occlusion."""
        offset = (self.target_centre - origin)[None]
        b = float(detection_values(offset, pan, tilt, size, self.spec.detection)[0])
        return b if b > 0 and self.sees(origin, self.target_centre[None])[0] else 0.0

    def detect(self, searcher: int, look_number: int, origin: np.ndarray, pan: float, tilt: float,
               size: AngleSize) -> bool:
        """Whether the ``look_number``-th look of searcher ``searcher`` detects the target: one draw from
        its own seeded stream, so the outcome depends on nothing but the seed and the look."""
        b = self.true_b(origin, pan, tilt, size)
        draw = np.random.default_rng([self.seed, searcher, look_number, 7]).random()
        return bool(draw < b)

    def trial(self, target, seed: int) -> "SearchWorld":
        """The same room with the target at ``target`` and detections drawn from ``seed`` (for benchmarks
        that draw the target from a distribution); shares the ray-casting scene."""
        other = copy.copy(self)
        other.seed = seed
        other.target_cube = int(self.grid.index_of(np.asarray([target], dtype=float))[0])
        other.target_centre = self.grid.centres()[other.target_cube]
        return other
