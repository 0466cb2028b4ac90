"""Ray-cast camera views with known answers: the unit cube seen head-on from (0, -5, 0)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import CUBE_FACES, CUBE_VERTICES, base_scenario
from scene.camera_frame import world_from_camera
from scene.model import load_scene
from scene.render import PinholeView, SceneRenderer, colour_image
from scene.scenario import load_scenario

FOV = 0.5


@pytest.fixture
def cube(cube_scenario):
    return load_scene(load_scenario(cube_scenario))


@pytest.mark.parametrize("look", [(1.0, 2.0, 0.5), (0.0, 0.0, -1.0), (-3.0, 0.1, 7.0)])
def test_camera_frame_is_a_right_handed_rotation(look):
    position = np.array([0.3, -0.2, 0.1])
    rotation = world_from_camera(position, position + np.array(look))
    assert np.allclose(rotation.T @ rotation, np.eye(3)) and np.isclose(np.linalg.det(rotation), 1.0)
    assert np.allclose(rotation[:, 2], np.array(look) / np.linalg.norm(look))  # z forward
    if abs(look[2]) < 0.9 * np.linalg.norm(look):
        assert abs(rotation[2, 0]) < 1e-12 and rotation[2, 1] < 0  # x level, y pointing down


def test_head_on_view_of_the_cube(cube):
    view = PinholeView(np.array([0.0, -5.0, 0.0]), np.zeros(3), FOV, 320, 240)
    rendered = SceneRenderer(cube).render(view)
    assert rendered.depth.shape == (240, 320)
    # pixel centres next to the axis: the front face y = -0.5 at 4.5 m, seen square-on
    ray_angle = math.atan(math.hypot(0.5, 0.5) / view.focal_pixels)
    assert rendered.depth[120, 160] == pytest.approx(4.5 / math.cos(ray_angle), abs=1e-5)
    assert rendered.shade[120, 160] == pytest.approx(math.cos(ray_angle), abs=1e-5)
    # the face spans +-0.5 m at 4.5 m: 2 f 0.5 / 4.5 pixels across the middle row
    expected = 2 * view.focal_pixels * 0.5 / 4.5
    assert abs((rendered.triangle[120] >= 0).sum() - expected) <= 1.0
    front = {k for k, face in enumerate(CUBE_FACES) if np.all(CUBE_VERTICES[face][:, 1] == -0.5)}
    assert set(np.unique(rendered.triangle[rendered.triangle >= 0])) == front
    assert np.isinf(rendered.depth[0, 0]) and rendered.triangle[0, 0] == -1


def test_projection_agrees_with_the_rays(cube):
    view = PinholeView(np.array([0.0, -5.0, 0.0]), np.zeros(3), FOV, 320, 240)
    corners = np.array([[-0.5, -0.5, -0.5], [0.5, -0.5, 0.5]])
    (x0, y0), (x1, y1) = view.project(corners)
    assert x0 < x1 and y0 > y1  # +x is right, +z is up in the image
    rows, cols = np.nonzero(SceneRenderer(cube).render(view).triangle >= 0)
    assert cols.min() == pytest.approx(x0, abs=1.0) and cols.max() + 1 == pytest.approx(x1, abs=1.0)
    assert rows.min() == pytest.approx(y1, abs=1.0) and rows.max() + 1 == pytest.approx(y0, abs=1.0)
    assert np.isnan(view.project(np.array([[0.0, -9.0, 0.0]]))).all()  # behind the camera


def test_a_wall_hides_the_cube(factory):
    wall = np.array([[-2.0, -2.0, -2.0], [2.0, -2.0, -2.0], [2.0, -2.0, 2.0], [-2.0, -2.0, 2.0]])
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES), "Wall": (wall, np.array([[0, 1, 2], [0, 2, 3]]))})
    scene = load_scene(load_scenario(factory.scenario(base_scenario())))
    view = PinholeView(np.array([0.0, -5.0, 0.0]), np.zeros(3), FOV, 320, 240)
    rendered = SceneRenderer(scene).render(view)
    hit = rendered.triangle >= 0
    assert hit.all() and np.all(scene.triangle_object[rendered.triangle] == 1)  # only the wall, 3 m away
    assert np.allclose(rendered.depth[hit].min(), 3.0, atol=1e-4)
    colours = np.array([[255, 0, 0]] * len(scene.triangles), dtype=np.uint8)
    image = colour_image(rendered, colours)
    assert image.shape == (240, 320, 3) and image[..., 1:].max() == 0 and image[..., 0].min() > 0
