"""Candidate viewpoints: voxel centres of the range of motion, minus infeasible ones (SPEC 3.1).

A candidate is infeasible if the camera body sphere touches a scene surface
(python-fcl, sphere against each object's BVH) or lies inside a closed object
(a BVH mesh is hollow, so an inside test is needed as well).
"""
from __future__ import annotations

from dataclasses import dataclass

import fcl
import numpy as np

from scene.model import SceneModel
from scene.resources import axis_counts
from scene.scenario import Box
from scene.types import BoolArray, FloatArray


def voxel_centres(box: Box, voxel_size: float) -> FloatArray:
    """(n, 3) float, metres: centres from ``min + voxel/2`` in steps of ``voxel`` while ``<= max``.

    Ordered x fastest, then y, then z, so that candidate ids are stable.
    """
    axes = [np.round(lo + voxel_size * (0.5 + np.arange(count)), 12)
            for lo, count in zip(box.min, axis_counts(box.min, box.max, voxel_size))]
    zz, yy, xx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    return np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)


def _bvh(vertices: FloatArray, faces: np.ndarray) -> fcl.BVHModel:
    model = fcl.BVHModel()
    model.beginModel(len(vertices), len(faces))
    model.addSubModel(np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(faces, dtype=np.int32))
    model.endModel()
    return model


@dataclass
class CollisionWorld:
    """Scene objects as FCL collision objects, for body-sphere queries."""

    objects: list[fcl.CollisionObject]
    lower: FloatArray
    """(k, 3) float: AABB minimum of each object, metres."""
    upper: FloatArray
    closed: list[bool]

    @classmethod
    def from_scene(cls, scene: SceneModel) -> "CollisionWorld":
        meshes = [obj.mesh for obj in scene.objects]
        return cls(
            objects=[fcl.CollisionObject(_bvh(m.vertices, m.faces), fcl.Transform()) for m in meshes],
            lower=np.array([m.bounds[0] for m in meshes]),
            upper=np.array([m.bounds[1] for m in meshes]),
            closed=[bool(m.is_watertight) for m in meshes],
        )

    def sphere_touches(self, centre: FloatArray, radius: float, candidates: list[int] | None = None) -> bool:
        """True if a sphere at ``centre`` (3,) touches the surface of any object."""
        sphere = fcl.CollisionObject(fcl.Sphere(max(radius, 1e-9)), fcl.Transform(np.asarray(centre, dtype=np.float64)))
        near = np.all((centre >= self.lower - radius) & (centre <= self.upper + radius), axis=1)
        for k in np.flatnonzero(near) if candidates is None else candidates:
            # a fresh result per query: python-fcl results accumulate contacts
            if fcl.collide(sphere, self.objects[k], fcl.CollisionRequest(), fcl.CollisionResult()):
                return True
        return False


def inside_closed_object(scene: SceneModel, world: CollisionWorld, points: FloatArray) -> BoolArray:
    """(n,) bool: points inside any watertight object (ray-parity test of trimesh), of those whose
    bounding box meets the points' (``world``'s boxes: asking each mesh for its own, which trimesh
    checks against a hash of its vertices, was minutes for a 4,096-camera plant's 1,024 entries)."""
    inside = np.zeros(len(points), dtype=bool)
    if len(points) == 0:
        return inside
    meets = np.all(world.lower <= points.max(axis=0), axis=1) & np.all(world.upper >= points.min(axis=0), axis=1)
    for k in np.flatnonzero(meets & np.asarray(world.closed, dtype=bool)):
        box = np.all((points >= world.lower[k]) & (points <= world.upper[k]), axis=1)
        if box.any():
            inside[np.flatnonzero(box)] |= _contains(scene.objects[k].mesh, points[box])
    return inside


def _contains(mesh, points: FloatArray) -> BoolArray:
    """``mesh.contains(points)`` by an intersector of its own, dropped after the test: the mesh's own keeps
    its Embree scene for the mesh's lifetime, and embreex crashes the process (a segmentation fault) once
    about a thousand are alive (a 4,096-camera plant floor, 3,000 closed objects)."""
    return type(mesh.ray)(mesh).contains_points(points)


def feasible_mask(scene: SceneModel, world: CollisionWorld, positions: FloatArray, body_radius: float) -> BoolArray:
    """(n,) bool: the body sphere at each position is clear of every object."""
    ok = ~inside_closed_object(scene, world, positions)
    for k in np.flatnonzero(ok):
        if world.sphere_touches(positions[k], body_radius):
            ok[k] = False
    return ok


def candidate_positions(scene: SceneModel, world: CollisionWorld, box: Box, voxel_size: float, body_radius: float) -> FloatArray:
    """(n, 3) float, metres: the feasible candidate viewpoints of one range of motion."""
    centres = voxel_centres(box, voxel_size)
    return centres[feasible_mask(scene, world, centres, body_radius)]
