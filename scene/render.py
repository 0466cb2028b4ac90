"""What a camera sees: ray-cast images of the scene (thesis figures 5.8, 5.13: each camera's view).

Camera frames and their roll are scene.camera_frame's (OpenCV / rerun RDF: x right, y down,
z forward), so ``world_from_camera`` poses a rerun frustum directly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scene.camera_frame import world_from_camera
from scene.model import SceneModel
from scene.types import FloatArray, IntArray
from scene.visibility import RayScene


@dataclass(frozen=True)
class PinholeView:
    """A pinhole camera: ``fov_y`` radians across the image height, ``width`` x ``height`` pixels."""

    position: FloatArray
    look_at: FloatArray
    fov_y: float
    width: int = 320
    height: int = 240

    @property
    def focal_pixels(self) -> float:
        return 0.5 * self.height / math.tan(0.5 * self.fov_y)

    def rays(self) -> FloatArray:
        """(height * width, 3) float unit directions through the pixel centres, row-major."""
        u = (np.arange(self.width) + 0.5 - 0.5 * self.width) / self.focal_pixels
        v = (np.arange(self.height) + 0.5 - 0.5 * self.height) / self.focal_pixels
        uu, vv = np.meshgrid(u, v)
        in_camera = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=1)
        directions = in_camera @ world_from_camera(self.position, self.look_at).T
        return directions / np.linalg.norm(directions, axis=1, keepdims=True)

    def project(self, points_in_world: FloatArray) -> FloatArray:
        """(n, 2) float pixel coordinates (x, y) of points (n, 3); NaN behind the camera."""
        in_camera = (np.asarray(points_in_world) - self.position) @ world_from_camera(self.position, self.look_at)
        with np.errstate(divide="ignore", invalid="ignore"):
            pixels = self.focal_pixels * in_camera[:, :2] / in_camera[:, 2:3]
        pixels += [0.5 * self.width, 0.5 * self.height]
        pixels[in_camera[:, 2] <= 0] = np.nan
        return pixels


@dataclass(frozen=True)
class Rendered:
    """One ray-cast image: ``depth`` (h, w) float32 metres (inf where nothing is hit), ``triangle``
    (h, w) int scene triangle per pixel (-1 where nothing is hit), ``shade`` (h, w) float32 in [0, 1]
    (|cos| of the angle between ray and surface)."""

    depth: np.ndarray
    triangle: IntArray
    shade: np.ndarray


class SceneRenderer:
    """First-hit ray casting of a whole scene with Embree (robust mode, scene-centred float32)."""

    def __init__(self, scene: SceneModel):
        self.scene = scene
        self._rays = RayScene.of(scene)
        self._normals = scene.triangle_normals

    def render(self, view: PinholeView) -> Rendered:
        directions = view.rays()
        found = self._rays.first_hits(np.asarray(view.position, dtype=np.float64), directions)
        triangle = found["primID"].astype(np.int64)
        hit = triangle >= 0
        depth = np.where(hit, found["tfar"], np.inf).astype(np.float32)
        shade = np.zeros(len(triangle), dtype=np.float32)
        shade[hit] = np.abs(np.einsum("nk,nk->n", self._normals[triangle[hit]], directions[hit]))
        shape = (view.height, view.width)
        return Rendered(depth.reshape(shape), triangle.reshape(shape), shade.reshape(shape))


def colour_image(rendered: Rendered, triangle_colours: np.ndarray, background=(24, 24, 32)) -> np.ndarray:
    """(h, w, 3) uint8: each pixel its triangle's colour (``triangle_colours`` (N, 3) uint8), Lambert shaded."""
    image = np.empty(rendered.triangle.shape + (3,), dtype=np.uint8)
    image[:] = background
    hit = rendered.triangle >= 0
    light = 0.25 + 0.75 * rendered.shade[hit][:, None]
    image[hit] = np.clip(triangle_colours[rendered.triangle[hit]] * light, 0, 255).astype(np.uint8)
    return image
