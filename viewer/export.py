"""``vantage export``: a result's final cameras as files other tools read (camera JSON, coverage PLY;
the glTF scene is viewer.gltf's).

Poses follow scene.camera_frame (OpenCV axes and the roll rule), the same frames the rerun
recording and the rendered views use.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from scene.camera_frame import image_size_px, intrinsics, world_from_camera_pose
from scene.evaluation import Placement, inspected_by, read_placements, run_settings
from scene.output import atomic_write, write_json
from scene.problem import Problem, build_problem
from scene.scenario import load_scenario
from scene.types import BoolArray, FloatArray, IntArray
from viewer import palette


@dataclass(frozen=True)
class ExportedCamera:
    """One final camera. ``world_from_camera`` (4, 4) float, metres, OpenCV axes; ``K`` (3, 3) float,
    pixels; ``inspected`` (F,) bool over the target set's facets."""

    camera_id: str
    target: str
    look_at: FloatArray
    world_from_camera: FloatArray
    K: FloatArray
    width_px: int
    height_px: int
    inspected: BoolArray


@dataclass(frozen=True)
class Arrangement:
    problem: Problem
    cameras: tuple[ExportedCamera, ...]

    @property
    def counts(self) -> IntArray:
        """(F,) int: how many of the cameras inspect each target facet."""
        inspected = [camera.inspected for camera in self.cameras]
        return np.sum(inspected, axis=0, dtype=np.int64) if inspected else np.zeros(
            self.problem.scene.targets.n_faces, dtype=np.int64)


def load_arrangement(result_path: str | Path, scenario_path: str | None = None,
                     agents: int | None = None) -> Arrangement:
    """The cameras of a result file, posed in the scene of its run (or of the scenario given)."""
    if scenario_path is None:
        settings = run_settings(result_path)
        scenario = load_scenario(settings.pop("path"), **settings)
    else:
        scenario = load_scenario(scenario_path, agents=agents)
    problem = build_problem(scenario)
    return arrangement_of(problem, read_placements(result_path, scenario, problem.scene.targets.names))


def arrangement_of(problem: Problem, placements: list[Placement]) -> Arrangement:
    """The cameras of ``placements``, posed in the problem's scene."""
    cameras = {camera.id: camera for camera in problem.scenario.cameras}
    inspected = inspected_by(problem, placements)
    return Arrangement(problem, tuple(
        _exported(problem, placement, cameras[placement.camera_id], row)
        for placement, row in zip(placements, inspected)))


def _exported(problem: Problem, placement: Placement, camera, inspected: BoolArray) -> ExportedCamera:
    optics = problem.model_of(camera).optics
    look_at = problem.scene.targets.centroids[problem.scene.targets.target_index(placement.target)]
    width, height = image_size_px(optics)
    return ExportedCamera(placement.camera_id, placement.target, look_at,
                          world_from_camera_pose(np.asarray(placement.position), look_at), intrinsics(optics),
                          width, height, inspected)


def write_cameras_json(path: str | Path, arrangement: Arrangement) -> None:
    """``{"convention", "cameras": [{"id", "target", "world_from_camera", "K", "width_px", "height_px",
    "inspected_facets"}]}``; facet indices are into the target set (``vantage features``' facet ids)."""
    write_json(path, {
        "convention": "world_from_camera: 4 x 4, metres, camera axes x right, y down, z forward (OpenCV); "
                      "K: pixels, integer coordinates at pixel centres",
        "cameras": [{"id": camera.camera_id, "target": camera.target,
                     "world_from_camera": camera.world_from_camera.tolist(), "K": camera.K.tolist(),
                     "width_px": camera.width_px, "height_px": camera.height_px,
                     "inspected_facets": np.flatnonzero(camera.inspected).tolist()}
                    for camera in arrangement.cameras]})


def target_mesh(arrangement: Arrangement, target: int | None = None) -> trimesh.Trimesh:
    """The target facets (all, or one target's) with a vertex per corner, so that each facet keeps its own
    colour: inspected by how many cameras (face attribute ``cameras``, face colours of palette.camera_counts)
    and ``target`` (index into the target names)."""
    targets = arrangement.problem.scene.targets
    chosen = np.arange(targets.n_faces) if target is None else np.flatnonzero(targets.face_target == target)
    counts = arrangement.counts[chosen]
    corners = targets.vertices[targets.faces[chosen]].reshape(-1, 3)
    mesh = trimesh.Trimesh(corners, np.arange(len(corners)).reshape(-1, 3), process=False)
    mesh.visual.face_colors = np.column_stack([palette.camera_counts(counts), np.full(len(counts), 255)])
    mesh.face_attributes["cameras"] = counts.astype(np.int32)
    mesh.face_attributes["target"] = targets.face_target[chosen].astype(np.int32)
    return mesh


def write_coverage_ply(path: str | Path, arrangement: Arrangement) -> None:
    """Binary PLY of every target facet with face properties ``cameras`` (count), ``target`` and colour."""
    payload = trimesh.exchange.ply.export_ply(target_mesh(arrangement), encoding="binary")
    with atomic_write(path, "wb") as stream:
        stream.write(payload)
