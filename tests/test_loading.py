"""Scene files: object names survive loading in every format; targets and transforms as SPEC says."""
from __future__ import annotations

import ezdxf
import numpy as np
import pytest
import trimesh

from conftest import CUBE_FACES, CUBE_VERTICES, base_scenario
from scene.loading import read_scene_file
from scene.model import load_scene
from scene.scenario import load_scenario


def test_obj_objects_stay_apart(factory):
    wall = CUBE_VERTICES * [2.0, 0.1, 2.0] + [0, -2, 0]
    path = factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES), "Wall": (wall, CUBE_FACES),
                          "Target2": (CUBE_VERTICES + 3.0, CUBE_FACES)})
    objects = {obj.name: obj for obj in read_scene_file(path)}
    assert sorted(objects) == ["Target1", "Target2", "Wall"]
    assert all(len(obj.faces) == 12 and len(obj.vertices) == 8 for obj in objects.values())
    np.testing.assert_allclose(objects["Target2"].vertices.min(axis=0), [2.5, 2.5, 2.5])


def test_default_targets_are_target_named(factory):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES), "Target12": (CUBE_VERTICES + 3, CUBE_FACES),
                   "TargetPost": (CUBE_VERTICES - 3, CUBE_FACES), "Wall": (CUBE_VERTICES + [0, 6, 0], CUBE_FACES)})
    scene = load_scene(load_scenario(factory.scenario(base_scenario())))
    assert scene.targets.names == ("Target1", "Target12")
    assert scene.targets.n_vertices == 16 and scene.targets.n_faces == 24 and scene.targets.n_edges == 36


def test_dxf_3dface_triangles_and_quads_by_layer(tmp_path):
    document = ezdxf.new()
    space = document.modelspace()
    space.add_3dface([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], dxfattribs={"layer": "Target1"})
    space.add_3dface([(0, 0, 1), (1, 0, 1), (1, 1, 1), (1, 1, 1)], dxfattribs={"layer": "Wall"})
    path = tmp_path / "scene.dxf"
    document.saveas(path)
    objects = {obj.name: obj for obj in read_scene_file(path)}
    assert len(objects["Target1"].faces) == 2  # a quad is two triangles
    assert len(objects["Wall"].faces) == 1     # 4th corner == 3rd: a triangle
    area = trimesh.Trimesh(objects["Target1"].vertices, objects["Target1"].faces, process=False).area
    assert area == pytest.approx(1.0)


@pytest.mark.parametrize("suffix", ["glb", "gltf"])
def test_gltf_node_names(tmp_path, suffix):
    scene = trimesh.Scene()
    scene.add_geometry(trimesh.creation.box(), geom_name="Target1", node_name="Target1")
    scene.add_geometry(trimesh.creation.icosphere(), geom_name="Pillar", node_name="Pillar",
                       transform=trimesh.transformations.translation_matrix([3, 0, 0]))
    path = tmp_path / f"scene.{suffix}"
    scene.export(path)
    objects = {obj.name: obj for obj in read_scene_file(path)}
    assert sorted(objects) == ["Pillar", "Target1"]
    assert objects["Pillar"].vertices[:, 0].mean() == pytest.approx(3.0, abs=1e-6)  # node transform applied


@pytest.mark.parametrize("suffix", ["stl", "ply", "off"])
def test_single_mesh_formats_named_after_file(tmp_path, suffix):
    path = tmp_path / f"Target1.{suffix}"
    trimesh.creation.box().export(path)
    (obj,) = read_scene_file(path)
    assert obj.name == "Target1" and len(obj.faces) == 12


def test_transform_rotates_then_translates(factory):
    factory.scene({"Target1": (CUBE_VERTICES + [1.0, 0.0, 0.0], CUBE_FACES)})
    data = base_scenario()
    data["scene"]["transform"] = {"translate": [0.8, 0.6, 0.0], "rotate_deg": [0, 0, 90]}
    scene = load_scene(load_scenario(factory.scenario(data)))
    # centroid (1, 0, 0) rotated 90 deg about z -> (0, 1, 0), then translated
    np.testing.assert_allclose(scene.targets.centroids[0], [0.8, 1.6, 0.0], atol=1e-12)


def test_winding_fixed_for_closed_objects(factory):
    flipped = CUBE_FACES[:, ::-1]
    factory.scene({"Target1": (CUBE_VERTICES, flipped)})
    scene = load_scene(load_scenario(factory.scenario(base_scenario())))
    centres = scene.targets.vertices[scene.targets.faces].mean(axis=1)
    assert (np.einsum("fk,fk->f", scene.targets.face_normals, centres) > 0).all()


def test_count_expansion_and_agents_override(cube_scenario):
    assert [c.id for c in load_scenario(cube_scenario).cameras] == ["cam-1", "cam-2"]
    assert [c.id for c in load_scenario(cube_scenario, agents=4).cameras] == ["cam-1", "cam-2", "cam-3", "cam-4"]
