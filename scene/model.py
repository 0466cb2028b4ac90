"""The scene model: named objects, the labelled targets and the target set.

SPEC section 3: the target set's vertices are merged by position, edges are
its distinct undirected edges, facets its triangles with outward normals.
"""
from __future__ import annotations

import dataclasses
import fnmatch
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from scene.errors import InputError
from scene.loading import RawObject, read_scene_file
from scene.scenario import DEFAULT_TARGET_PATTERN, Scenario, Transform
from scene.target_set import TargetSet
from scene.types import FloatArray, IntArray
from scene.units import metres_per_file_unit

MERGE_DIGITS = 8
"""Vertices closer than 1e-8 m are one vertex, as in trimesh's processing."""


def merge_positions(vertices: FloatArray) -> tuple[FloatArray, IntArray]:
    """Merge equal positions, keeping first-occurrence order.

    vertices : (n, 3) float, metres
    Returns (unique (k, 3) float, inverse (n,) int) with ``unique[inverse] ~ vertices``.
    """
    rounded = np.round(vertices, MERGE_DIGITS) + 0.0  # + 0.0 folds -0.0 into 0.0
    _, first, inverse = np.unique(rounded, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return vertices[first[order]], rank[inverse.reshape(-1)]


def world_from_scene(transform: Transform | None) -> FloatArray:
    """(4, 4) rigid transform: rotate about x, then y, then z, then translate."""
    matrix = np.eye(4)
    if transform is None:
        return matrix
    rx, ry, rz = np.radians(transform.rotate_deg)
    rotation = (
        trimesh.transformations.rotation_matrix(rz, [0, 0, 1])
        @ trimesh.transformations.rotation_matrix(ry, [0, 1, 0])
        @ trimesh.transformations.rotation_matrix(rx, [1, 0, 0])
    )
    matrix[:3, :3] = rotation[:3, :3]
    matrix[:3, 3] = transform.translate
    return matrix


def clean_mesh(obj: RawObject, world_from_file: FloatArray) -> trimesh.Trimesh:
    """Merge vertices, drop degenerate and repeated facets, fix winding if watertight."""
    vertices, inverse = merge_positions(trimesh.transform_points(obj.vertices, world_from_file))
    faces = inverse[obj.faces]
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    _, keep = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    faces = faces[np.sort(keep)]
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    area_ok = mesh.area_faces > 1e-16
    if not area_ok.all():
        mesh.update_faces(area_ok)
        mesh.remove_unreferenced_vertices()
    if mesh.is_watertight:
        trimesh.repair.fix_normals(mesh)
    return mesh


@dataclass(frozen=True)
class SceneObject:
    name: str
    mesh: trimesh.Trimesh
    is_target: bool


@dataclass(frozen=True)
class SceneModel:
    """Every triangle of the scene, targets first, with the target set.

    triangles : (N, 3, 3) float, metres; triangle k < F is target facet k
    triangle_object : (N,) int, index into ``objects``
    vertex_incident : CSR (offsets (V+1,), prims) of scene triangles touching each target vertex
    """

    objects: tuple[SceneObject, ...]
    triangles: FloatArray
    triangle_object: IntArray
    targets: TargetSet
    incident_offsets: IntArray
    incident_prims: IntArray

    @property
    def bounds(self) -> FloatArray:
        """(2, 3) float: min and max corner of all triangles."""
        flat = self.triangles.reshape(-1, 3)
        return np.stack([flat.min(axis=0), flat.max(axis=0)])

    @property
    def centre(self) -> FloatArray:
        """(3,) float: the middle of ``bounds`` (coordinates are centred on it before float32)."""
        low, high = self.bounds
        return (low + high) / 2.0

    @property
    def triangle_normals(self) -> FloatArray:
        """(N, 3) float unit normals of ``triangles`` by their winding (zero for a degenerate one)."""
        normals = np.cross(self.triangles[:, 1] - self.triangles[:, 0], self.triangles[:, 2] - self.triangles[:, 0])
        return normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)

    @property
    def diagonal(self) -> float:
        low, high = self.bounds
        return float(np.linalg.norm(high - low))

    def incident(self, vertex: int) -> IntArray:
        return self.incident_prims[self.incident_offsets[vertex]:self.incident_offsets[vertex + 1]]


def select_targets(path: Path, names: list[str], wanted: list[str] | None) -> list[str]:
    if wanted is None:
        chosen = [name for name in names if DEFAULT_TARGET_PATTERN.match(name)]
        if not chosen:
            raise InputError(path, "scene.targets", f"no object is named like Target<N>; objects are: {', '.join(names)}")
        return chosen
    chosen = []
    for pattern in wanted:
        matched = fnmatch.filter(names, pattern) if pattern not in names else [pattern]
        if not matched:
            raise InputError(path, "scene.targets", f"no object named {pattern!r}; objects are: {', '.join(names)}")
        chosen += matched
    return list(dict.fromkeys(chosen))


def _target_set(
    objects: list[SceneObject], vertices: FloatArray, faces: IntArray, n_target_faces: int
) -> tuple[TargetSet, IntArray]:
    """The target set and, for each of its vertices, the scene-wide vertex id."""
    target_faces_global = faces[:n_target_faces]
    used, local = np.unique(target_faces_global, return_inverse=True)
    target_faces = local.reshape(-1, 3)
    mesh = trimesh.Trimesh(vertices[used], target_faces, process=False)
    targets = [obj for obj in objects if obj.is_target]
    face_target = np.concatenate([np.full(len(obj.mesh.faces), k) for k, obj in enumerate(targets)])
    normals = np.concatenate([obj.mesh.face_normals for obj in targets])
    return TargetSet(
        names=tuple(obj.name for obj in targets),
        vertices=np.asarray(mesh.vertices),
        faces=target_faces,
        edges=np.asarray(mesh.edges_unique, dtype=np.int64),
        face_edges=np.asarray(mesh.faces_unique_edges, dtype=np.int64),
        face_normals=normals,
        face_areas=np.asarray(mesh.area_faces),
        face_target=face_target.astype(np.int64),
        centroids=np.stack([obj.mesh.centroid for obj in targets]),
    ), used


def build_scene(objects: list[SceneObject]) -> SceneModel:
    """Assemble the scene arrays; ``objects`` must list the targets first."""
    meshes = [obj.mesh for obj in objects]
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
    all_vertices = np.concatenate([m.vertices for m in meshes])
    all_faces = np.concatenate([m.faces + offsets[k] for k, m in enumerate(meshes)])
    vertices, inverse = merge_positions(all_vertices)
    faces = inverse[all_faces]
    n_target_faces = sum(len(obj.mesh.faces) for obj in objects if obj.is_target)
    targets, target_global = _target_set(objects, vertices, faces, n_target_faces)
    # CSR of scene triangles incident to each target vertex (their visibility rays start on these)
    prim_of_corner = np.repeat(np.arange(len(faces)), 3)
    corner_vertex = faces.reshape(-1)
    global_to_target = np.full(len(vertices), -1)
    global_to_target[target_global] = np.arange(len(target_global))
    corner_target = global_to_target[corner_vertex]
    keep = corner_target >= 0
    order = np.lexsort((prim_of_corner[keep], corner_target[keep]))
    incident_prims = prim_of_corner[keep][order]
    counts = np.bincount(corner_target[keep], minlength=len(target_global))
    incident_offsets = np.concatenate([[0], np.cumsum(counts)])
    triangle_object = np.concatenate([np.full(len(m.faces), k) for k, m in enumerate(meshes)])
    return SceneModel(
        objects=tuple(objects),
        triangles=vertices[faces],
        triangle_object=triangle_object.astype(np.int64),
        targets=targets,
        incident_offsets=incident_offsets.astype(np.int64),
        incident_prims=incident_prims.astype(np.int64),
    )


def load_scene(scenario: Scenario) -> SceneModel:
    """Read the scenario's scene file, apply its transform and label the targets."""
    raw = read_scene_file(scenario.scene_path)
    scale = metres_per_file_unit(scenario.scene_path, scenario.spec.scene.units, (scenario.path, "scene.units"))
    world_from_file = world_from_scene(scenario.spec.scene.transform) @ np.diag([scale, scale, scale, 1.0])
    names = [obj.name for obj in raw]
    target_names = select_targets(scenario.path, names, scenario.spec.scene.targets)
    by_name = {obj.name: obj for obj in raw}
    objects = [SceneObject(name, clean_mesh(by_name[name], world_from_file), True) for name in target_names]
    objects += [SceneObject(obj.name, clean_mesh(obj, world_from_file), False) for obj in raw if obj.name not in target_names]
    for obj in objects:
        if len(obj.mesh.faces) == 0:
            raise InputError(scenario.scene_path, f"object {obj.name}", "every facet is degenerate (zero area)")
    weights = scenario.spec.scene.weights or {}
    for name in weights:
        if name not in target_names:
            raise InputError(scenario.path, f"scene.weights.{name}",
                             f"no target named {name!r}; targets are {', '.join(target_names)}")
    if weights and not any(weights.get(name, 1.0) > 0 for name in target_names):
        raise InputError(scenario.path, "scene.weights", "every target weighs 0: nothing would be worth inspecting")
    return with_weights(build_scene(objects), weights)


def with_weights(scene: SceneModel, weights: dict[str, float]) -> SceneModel:
    """``scene`` with the named targets' weights (the others keep theirs); the geometry is shared."""
    if not weights:
        return scene
    return dataclasses.replace(scene, targets=scene.targets.with_weights(weights))



def describe_objects(path: str | Path, units: str | None = None) -> list[dict]:
    """What a scene file holds, as ``vantage objects`` prints it: per object its name, triangles and
    vertices (after merging), bounds in metres and whether it is closed; InputError for a bad file."""
    path = Path(path)
    scale = metres_per_file_unit(path, units, (path, "--units"))
    rows = []
    for obj in read_scene_file(path):
        mesh = clean_mesh(obj, np.diag([scale, scale, scale, 1.0]))
        rows.append({"name": obj.name, "triangles": len(mesh.faces), "vertices": len(mesh.vertices),
                     "bounds": mesh.bounds.tolist() if len(mesh.faces) else None, "closed": bool(mesh.is_watertight)})
    return rows
