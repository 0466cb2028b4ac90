"""The roll rule and the intrinsics, with answers worked by hand."""
from __future__ import annotations

import math

import numpy as np

from scene.camera_frame import image_size_px, intrinsics, vertical_fov, world_from_camera, world_from_camera_pose
from scene.optics import OpticsModel
from viewer import palette
from viewer.export import ExportedCamera
from viewer.gltf import frustum_segments

OPTICS = OpticsModel(focal_length=0.012, aperture=0.003, image_distance=0.01207, image_min_dim=0.0048,
                     blur_circle=1e-5, pixel_size=1e-5, min_edge_pixels=2)


def test_a_level_camera_has_world_up_as_image_up():
    rotation = world_from_camera([0.0, -5.0, 0.0], [0.0, 0.0, 0.0])
    right, down, forward = rotation.T
    assert np.allclose(forward, [0, 1, 0]) and np.allclose(down, [0, 0, -1]) and np.allclose(right, [1, 0, 0])


def test_a_camera_looking_straight_down_takes_world_minus_y_as_image_down():
    right, down, forward = world_from_camera([1.0, 2.0, 5.0], [1.0, 2.0, 0.0]).T
    assert np.allclose(forward, [0, 0, -1]) and np.allclose(down, [0, -1, 0]) and np.allclose(right, [1, 0, 0])


def test_a_tilted_camera_keeps_a_right_handed_frame_with_no_roll():
    pose = world_from_camera_pose([2.0, 1.0, 3.0], [0.0, 0.0, 0.5])
    rotation = pose[:3, :3]
    assert np.allclose(rotation.T @ rotation, np.eye(3)) and np.isclose(np.linalg.det(rotation), 1.0)
    assert np.isclose(rotation[2, 0], 0.0)  # the image's x axis is level: no roll
    assert rotation[2, 1] < 0 and np.allclose(pose[:3, 3], [2, 1, 3]) and np.allclose(pose[3], [0, 0, 0, 1])


def test_intrinsics_of_the_bundled_optics():
    # 4.8 mm / 10 um = 480 pixels a side; f = d / pixel = 12.07 mm / 10 um = 1207 pixels
    assert image_size_px(OPTICS) == (480, 480)
    assert np.allclose(intrinsics(OPTICS), [[1207, 0, 239.5], [0, 1207, 239.5], [0, 0, 1]])
    height = image_size_px(OPTICS)[1]
    assert math.isclose(vertical_fov(height, intrinsics(OPTICS)[1, 1]), OPTICS.fov_full_angle)  # the cone spans it


def test_the_frustum_reaches_the_image_corners_at_the_look_at_depth():
    position, look_at = np.array([0.0, -5.0, 1.0]), np.array([0.0, 0.0, 1.0])
    pose = world_from_camera_pose(position, look_at)
    camera = ExportedCamera("cam-1", "T", look_at, pose, intrinsics(OPTICS), 480, 480, np.zeros(0, bool))
    segments = frustum_segments(camera)
    corners = segments[:4, 1]
    assert np.allclose(segments[:4, 0], position) and np.allclose(corners[:, 1], 0.0)  # all at depth 5
    half = 5.0 * 240 / 1207  # half the image side, seen at 5 m
    assert np.allclose(np.abs(corners[:, [0, 2]] - [0, 1]), half)
    assert np.allclose(corners[0], [-half, 0, 1 + half])  # pixel (0, 0) is top left: left and up


def test_camera_count_colours_are_grey_for_none_and_distinct_for_each_count():
    colours = palette.camera_counts(np.array([0, 1, 2, 3, 0]))
    assert tuple(colours[0]) == tuple(colours[4]) == palette.UNINSPECTED
    assert len({tuple(c) for c in colours[1:4]}) == 3 and palette.UNINSPECTED not in {tuple(c) for c in colours[1:4]}
