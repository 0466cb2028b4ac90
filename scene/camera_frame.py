"""A camera's frame and intrinsics, the one rule every picture and export uses.

The thesis fixes a camera's position and viewing direction, not its rotation about that
direction. Vantage's rule (the *roll rule*): the image's y axis (down) points as close to world
-z as it can, i.e. world "up" is up in the image; a camera looking straight up or down
(within 2.6 degrees) takes world -y as its image y axis instead. Frames follow OpenCV, which
is also rerun's RDF pinhole: x right, y down, z forward.
"""
from __future__ import annotations

import math

import numpy as np

from scene.optics import OpticsModel
from scene.types import FloatArray

UP = np.array([0.0, 0.0, 1.0])
UP_WHEN_VERTICAL = np.array([0.0, 1.0, 0.0])
VERTICAL_COS = 0.999


def world_from_camera(position: FloatArray, look_at: FloatArray) -> FloatArray:
    """(3, 3) float rotation whose columns are the camera's right, down and forward axes in the world."""
    position, look_at = np.asarray(position, dtype=np.float64), np.asarray(look_at, dtype=np.float64)
    forward = look_at - position
    forward /= max(np.linalg.norm(forward), 1e-12)
    up = UP if abs(forward @ UP) < VERTICAL_COS else UP_WHEN_VERTICAL
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.column_stack([right, down, forward])


def world_from_camera_pose(position: FloatArray, look_at: FloatArray) -> FloatArray:
    """(4, 4) float homogeneous pose: camera (OpenCV axes, metres) to world."""
    pose = np.eye(4)
    pose[:3, :3] = world_from_camera(position, look_at)
    pose[:3, 3] = position
    return pose


def image_size_px(optics: OpticsModel) -> tuple[int, int]:
    """(width, height) in pixels: the sensor's, if the optics name it (a datasheet's do); else, since
    thesis optics give only the sensor's smaller side ``image_min_dim`` (the field of view is the cone
    it spans), a square image, that side in pixels."""
    if optics.width_px is not None and optics.height_px is not None:
        return optics.width_px, optics.height_px
    side = max(1, round(optics.image_min_dim / optics.pixel_size))
    return side, side


def intrinsics(optics: OpticsModel) -> FloatArray:
    """(3, 3) float K in pixels (OpenCV: integer coordinates at pixel centres, so the principal point
    is ((w - 1) / 2, (h - 1) / 2)); focal length in pixels = image distance / pixel size."""
    width, height = image_size_px(optics)
    focal = optics.image_distance / optics.pixel_size
    return np.array([[focal, 0.0, (width - 1) / 2.0], [0.0, focal, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def vertical_fov(height_px: int, focal_px: float) -> float:
    """Full vertical field of view, radians, of an image ``height_px`` pixels high with focal length
    ``focal_px`` pixels (K[1, 1]); for thesis optics, the thesis cone's angle."""
    return 2.0 * math.atan(0.5 * height_px / focal_px)
