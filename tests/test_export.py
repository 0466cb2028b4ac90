"""vantage export: a real run's cameras as glTF, camera JSON and PLY; poses, K and facet counts checked
against the result file and against the scene's own feature tables, not against the exporter."""
from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest
import trimesh

import launcher
from conftest import ROOT
from launch.run import run
from scene.optics import OpticsModel
from scene.problem import build_problem
from scene.scenario import load_scenario

SCENARIO = ROOT / "scenarios" / "multi_target_3cams.yaml"


@pytest.fixture(scope="module")
def exported(tmp_path_factory, shared_bus):
    """A coverage run of three cameras and its three exports."""
    folder = tmp_path_factory.mktemp("export")
    assert run(str(SCENARIO), out=str(folder / "out"), mode="coverage", connect=shared_bus) == 0
    files = {"gltf": folder / "scene.glb", "json": folder / "cameras.json", "ply": folder / "coverage.ply"}
    assert launcher.main(["export", str(folder / "out" / "result.json"), "--gltf", str(files["gltf"]),
                          "--json", str(files["json"]), "--ply", str(files["ply"])]) == 0
    result = json.loads((folder / "out" / "result.json").read_text())
    return result, files


def _gltf_tree(path) -> dict:
    """The JSON chunk of a .glb (header 12 bytes, then chunk length, type, data)."""
    payload = path.read_bytes()
    length, kind = struct.unpack("<I4s", payload[12:20])
    assert payload[:4] == b"glTF" and kind == b"JSON"
    return json.loads(payload[20:20 + length])


def _final_agents(result: dict) -> list[dict]:
    return [agent for agent in result["agents"] if "position" in agent]


def test_the_gltf_has_one_camera_node_per_final_camera_at_its_pose(exported):
    result, files = exported
    agents = _final_agents(result)
    scene = trimesh.load(files["gltf"])  # loads back: the meshes of the scene and the targets
    assert {"Target1", "Target2"} <= set(scene.geometry)
    tree = _gltf_tree(files["gltf"])
    nodes = {node["name"]: node for node in tree["nodes"] if "camera" in node}
    assert sorted(nodes) == sorted(agent["id"] for agent in agents)
    for agent in agents:
        world_from_gltf = np.array(nodes[agent["id"]]["matrix"]).reshape(4, 4).T  # column-major
        position, look_at = np.array(agent["position"]), np.array(agent["look_at"])
        assert np.allclose(world_from_gltf[:3, 3], position)
        towards = (look_at - position) / np.linalg.norm(look_at - position)
        assert np.allclose(-world_from_gltf[:3, 2], towards)  # a glTF camera looks down its -z
        assert world_from_gltf[2, 1] > 0  # the roll rule: the image's up is world up
        camera = tree["cameras"][nodes[agent["id"]]["camera"]]["perspective"]
        optics = OpticsModel.from_spec(load_scenario(SCENARIO).cameras[0].optics)
        assert camera["aspectRatio"] == 1.0 and math.isclose(camera["yfov"], optics.fov_full_angle)  # the thesis cone


def test_k_projects_the_look_at_point_to_the_image_centre(exported):
    result, files = exported
    cameras = {camera["id"]: camera for camera in json.loads(files["json"].read_text())["cameras"]}
    for agent in _final_agents(result):
        camera = cameras[agent["id"]]
        world_from_camera, K = np.array(camera["world_from_camera"]), np.array(camera["K"])
        assert np.allclose(world_from_camera[:3, 3], agent["position"])
        in_camera = np.linalg.inv(world_from_camera) @ np.append(agent["look_at"], 1.0)
        assert in_camera[2] > 0
        pixel = K @ in_camera[:3]
        centre = [(camera["width_px"] - 1) / 2, (camera["height_px"] - 1) / 2]
        assert np.allclose(pixel[:2] / pixel[2], centre)
        assert np.allclose(world_from_camera[:3, :3].T @ world_from_camera[:3, :3], np.eye(3))


def test_facet_counts_equal_a_recomputation_from_the_feature_tables(exported):
    result, files = exported
    problem = build_problem(load_scenario(SCENARIO, mode="coverage"))
    targets = problem.scene.targets
    cameras = {camera.id: camera for camera in problem.scenario.cameras}
    expected, facets = np.zeros(targets.n_faces, dtype=int), {}
    for agent in _final_agents(result):
        entry = cameras[agent["id"]].entry
        candidates = problem.models[entry].candidates
        row = int(np.argmin(np.linalg.norm(candidates - agent["position"], axis=1)))
        inspected = problem.features(entry).bits("inspected", row, targets.target_index(agent["target"]))
        facets[agent["id"]] = np.flatnonzero(inspected).tolist()
        expected += inspected
    ply = trimesh.load(files["ply"], process=False)
    faces = ply.metadata["_ply_raw"]["face"]["data"]
    assert np.array_equal(faces["cameras"], expected)
    assert np.array_equal(faces["target"], targets.face_target)
    assert np.allclose(ply.vertices[ply.faces], targets.vertices[targets.faces])
    colours = np.column_stack([faces["red"], faces["green"], faces["blue"]])
    by_count = {int(k): {tuple(c) for c in colours[expected == k]} for k in np.unique(expected)}
    assert all(len(shades) == 1 for shades in by_count.values())  # one colour per camera count
    assert len(set.union(*by_count.values())) == len(by_count) >= 2
    written = {camera["id"]: camera["inspected_facets"] for camera in json.loads(files["json"].read_text())["cameras"]}
    assert written == facets


def test_export_of_a_greedy_result_needs_its_scenario(tmp_path, capsys):
    greedy = tmp_path / "greedy.json"
    assert launcher.main(["greedy", str(SCENARIO), "--out", str(greedy)]) == 0
    capsys.readouterr()
    assert launcher.main(["export", str(greedy), "--json", str(tmp_path / "c.json")]) == 2
    assert "run.scenario_file" in capsys.readouterr().err and not (tmp_path / "c.json").exists()
    assert launcher.main(["export", str(greedy), "--scenario", str(SCENARIO), "--json", str(tmp_path / "c.json")]) == 0
    placed = json.loads(greedy.read_text())["agents"]
    assert len(json.loads((tmp_path / "c.json").read_text())["cameras"]) == len(placed)


def test_export_with_nothing_to_write_is_refused(tmp_path, capsys):
    assert launcher.main(["export", str(tmp_path / "result.json")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--gltf, --json or --ply" in error[0]
