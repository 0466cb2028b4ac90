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
    files = {"gltf": folder / "scene.glb", "json": folder / "cameras.json", "ply": folder / "coverage.ply",
             "mcap": folder / "cameras.mcap"}
    assert launcher.main(["export", str(folder / "out" / "result.json"), "--gltf", str(files["gltf"]),
                          "--json", str(files["json"]), "--ply", str(files["ply"]), "--mcap", str(files["mcap"])]) == 0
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
    assert len(error) == 1 and "--gltf, --json, --ply or --mcap" in error[0]


def _mcap_messages(path) -> dict[str, tuple[str, bytes]]:
    """topic -> (schema name, CDR payload) of an MCAP file, read with the mcap library alone."""
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        return {channel.topic: (schema.name, message.data)
                for schema, channel, message in make_reader(stream).iter_messages()}


def test_the_mcap_holds_ros2_messages_that_rclpy_decodes_to_the_cameras(exported):
    """Decoded by real ROS 2 (rclpy's deserialize_message over the message packages' wheels), the poses and
    camera infos are the result's cameras: positions, the OpenCV optical axis towards the look-at, K, the
    image size; compared as messages, not bytes."""
    from geometry_msgs.msg import PoseArray, PoseStamped
    from rclpy.serialization import deserialize_message
    from scipy.spatial.transform import Rotation
    from sensor_msgs.msg import CameraInfo
    from visualization_msgs.msg import MarkerArray

    result, files = exported
    agents = _final_agents(result)
    cameras = {c["id"]: c for c in json.loads(files["json"].read_text())["cameras"]}
    topics = _mcap_messages(files["mcap"])
    poses = deserialize_message(topics["/vantage/camera_poses"][1], PoseArray)
    assert topics["/vantage/camera_poses"][0] == "geometry_msgs/msg/PoseArray" and poses.header.frame_id == "world"
    assert len(poses.poses) == len(agents)
    for agent, in_array in zip(agents, poses.poses):
        name = agent["id"].replace("-", "_")
        stamped = deserialize_message(topics[f"/vantage/{name}/pose"][1], PoseStamped)
        assert stamped.pose == in_array
        q = stamped.pose.orientation
        rotation = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
        position = np.array([stamped.pose.position.x, stamped.pose.position.y, stamped.pose.position.z])
        assert np.allclose(position, agent["position"])
        towards = np.array(agent["look_at"]) - position
        assert np.allclose(rotation[:, 2], towards / np.linalg.norm(towards))  # the optical axis is z
        assert rotation[:, 1] @ np.array([0.0, 0.0, 1.0]) <= 0.0  # image y is down: world up is up in the image
        info = deserialize_message(topics[f"/vantage/{name}/camera_info"][1], CameraInfo)
        assert info.header.frame_id == f"{name}_optical_frame"
        assert np.allclose(np.reshape(info.k, (3, 3)), cameras[agent["id"]]["K"])
        assert (info.width, info.height) == (cameras[agent["id"]]["width_px"], cameras[agent["id"]]["height_px"])
    markers = deserialize_message(topics["/vantage/scene"][1], MarkerArray)
    targets = [m for m in markers.markers if m.ns.startswith("target/")]
    assert sorted(m.ns for m in targets) == ["target/Target1", "target/Target2"]
    assert all(len(m.points) == len(m.colors) and len(m.points) % 3 == 0 and m.type == 11 for m in markers.markers)


def test_the_mcap_tf_static_frames_are_the_poses(exported):
    """/tf_static (tf2_msgs/TFMessage: no wheel of it here, decoded by mcap-ros2-support from the file's own
    schema) names each camera's optical frame under world, at its pose."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    result, files = exported
    with open(files["mcap"], "rb") as stream:
        decoded = {channel.topic: message for _, channel, _, message in
                   make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages()}
    frames = {t.child_frame_id: t for t in decoded["/tf_static"].transforms}
    for agent in _final_agents(result):
        transform = frames[agent["id"].replace("-", "_") + "_optical_frame"]
        assert transform.header.frame_id == "world"
        assert np.allclose([transform.transform.translation.x, transform.transform.translation.y,
                            transform.transform.translation.z], agent["position"])
