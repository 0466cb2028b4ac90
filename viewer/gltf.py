"""``vantage export --gltf``: the scene, its cameras and what they inspect as one binary glTF (.glb).

Occluders in grey, the target facets coloured by how many cameras inspect them (palette.camera_counts),
each camera a glTF perspective camera node (named after the camera) and its view frustum as lines,
out to its look-at point. glTF cameras look down their -z axis with +y up, so a node's matrix is the
OpenCV pose of scene.camera_frame turned half a turn about x.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from scene.camera_frame import vertical_fov
from scene.output import atomic_write
from viewer import palette
from viewer.export import Arrangement, ExportedCamera, target_mesh

GLTF_FROM_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
Z_NEAR = 0.01
"""metres: close enough for any body radius Vantage accepts, far enough for depth precision."""


def frustum_segments(camera: ExportedCamera) -> np.ndarray:
    """(8, 2, 3) float, metres: the apex to the image corners and the image rectangle, at the depth of
    the look-at point."""
    pose = camera.world_from_camera
    depth = float((camera.look_at - pose[:3, 3]) @ pose[:3, 2])
    pixels = np.array([[-0.5, -0.5], [camera.width_px - 0.5, -0.5],
                       [camera.width_px - 0.5, camera.height_px - 0.5], [-0.5, camera.height_px - 0.5]])
    rays = np.column_stack([pixels, np.ones(4)]) @ np.linalg.inv(camera.K).T
    corners = pose[:3, 3] + depth * rays @ pose[:3, :3].T
    apex = np.repeat(pose[:3, 3][None], 4, axis=0)
    return np.concatenate([np.stack([apex, corners], axis=1),
                           np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)])


def scene_of(arrangement: Arrangement) -> trimesh.Scene:
    """Meshes and frusta in world coordinates (metres); the camera nodes are added at export."""
    scene = trimesh.Scene()
    model = arrangement.problem.scene
    for obj in model.objects:
        if not obj.is_target:
            occluder = obj.mesh.copy()
            occluder.visual.face_colors = (*palette.OCCLUDER, 255)
            scene.add_geometry(occluder, node_name=obj.name, geom_name=obj.name)
    for index, name in enumerate(model.targets.names):
        scene.add_geometry(target_mesh(arrangement, index), node_name=name, geom_name=name)
    for index, camera in enumerate(arrangement.cameras):
        lines = trimesh.load_path(frustum_segments(camera))
        lines.colors = np.tile((*palette.cycle(index), 255), (len(lines.entities), 1))
        name = f"{camera.camera_id} frustum"
        scene.add_geometry(lines, node_name=name, geom_name=name)
    return scene


def _add_cameras(cameras: tuple[ExportedCamera, ...]):
    """A glTF tree post-processor: one perspective camera and one root node per exported camera."""
    def add(tree: dict) -> None:
        tree["cameras"] = []
        roots = tree["scenes"][tree.get("scene", 0)]["nodes"]
        for camera in cameras:
            tree["cameras"].append({"name": camera.camera_id, "type": "perspective", "perspective": {
                "yfov": vertical_fov(camera.height_px, float(camera.K[1, 1])),
                "aspectRatio": camera.width_px / camera.height_px, "znear": Z_NEAR}})
            matrix = camera.world_from_camera @ GLTF_FROM_OPENCV
            roots.append(len(tree["nodes"]))
            tree["nodes"].append({"name": camera.camera_id, "camera": len(tree["cameras"]) - 1,
                                  "matrix": matrix.T.ravel().tolist()})  # glTF matrices are column-major
    return add


def write_gltf(path: str | Path, arrangement: Arrangement) -> None:
    payload = trimesh.exchange.gltf.export_glb(scene_of(arrangement),
                                               tree_postprocessor=_add_cameras(arrangement.cameras))
    with atomic_write(path, "wb") as stream:
        stream.write(payload)
