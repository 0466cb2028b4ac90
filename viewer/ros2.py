"""An arrangement as ROS 2 messages, and an MCAP file of them (``vantage export --mcap``).

Messages are plain dicts in the shape of their ROS 2 definitions, encoded as CDR by mcap-ros2-support,
so that nothing of ROS 2 is needed to write them. The definitions are those of ROS 2's message
packages (geometry_msgs, sensor_msgs, visualization_msgs 5.5.1; std_msgs, builtin_interfaces; tf2_msgs'
TFMessage), comments left out, in ``viewer/ros2_msgs/<package>/<Name>.msg``.

Frames: ``world`` is the scene's frame; each camera's is ``<id>_optical_frame`` (OpenCV axes: x right,
y down, z forward, scene/camera_frame.py), ids with the characters ROS 2 names do not take replaced
by ``_``. Topics: ``/vantage/camera_poses`` (PoseArray, every camera), ``/vantage/<id>/pose``
(PoseStamped), ``/vantage/<id>/camera_info`` (CameraInfo), ``/vantage/scene`` (MarkerArray: the
target facets coloured by how many cameras inspect them, as the glTF export does, and the other
objects in grey) and ``/tf_static`` (TFMessage: world to each camera's frame). Live (``vantage run
--ros2``), the same payloads go on Zenoh keys named as zenoh-bridge-ros2dds names a topic's
(``vantage/camera_poses``, ``tf_static``), for the bridge to hand to ROS 2 nodes unchanged.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from scene.output import atomic_write
from scene.types import FloatArray
from viewer import palette
from viewer.export import Arrangement, ExportedCamera

MSG_DIR = Path(__file__).with_name("ros2_msgs")
WORLD = "world"
PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
              "int64", "uint64", "string", "wstring"}
TRIANGLE_LIST, ADD = 11, 0
"""visualization_msgs/Marker's type and action constants used here."""
OCCLUDER_GREY = (0.6, 0.6, 0.6, 1.0)


def definition(name: str) -> str:
    """The concatenated ROS 2 message definition of ``package/msg/Name`` (MCAP's ``ros2msg`` encoding):
    its own text, then each type it uses, after a line of ``=`` and ``MSG: package/Name``."""
    package, _, type_name = name.split("/")
    seen: dict[str, str] = {}
    _collect(package, type_name, seen)
    own = seen.pop(f"{package}/{type_name}")
    return own + "".join(f"\n{'=' * 80}\nMSG: {dependency}\n{text}" for dependency, text in seen.items())


def _collect(package: str, type_name: str, seen: dict[str, str]) -> None:
    key = f"{package}/{type_name}"
    if key in seen:
        return
    text = (MSG_DIR / package / f"{type_name}.msg").read_text().strip()
    seen[key] = text
    for line in text.splitlines():
        field_type = line.split()[0]
        base = re.sub(r"(\[.*\]|<=\d+)$", "", field_type)
        if base in PRIMITIVES:
            continue  # a primitive field, or a constant (constants are primitives)
        dep_package, dep_name = base.split("/") if "/" in base else (package, base)
        _collect(dep_package, dep_name, seen)


def frame_of(camera_id: str) -> str:
    return f"{ros_name(camera_id)}_optical_frame"


def ros_name(text: str) -> str:
    """``text`` as a ROS 2 name token: letters, digits and underscores, not starting with a digit."""
    token = re.sub(r"[^A-Za-z0-9_]", "_", text)
    return f"_{token}" if token[:1].isdigit() else token


def pose(world_from_camera: FloatArray) -> dict:
    """geometry_msgs/Pose of a (4, 4) camera-to-world transform."""
    x, y, z, w = Rotation.from_matrix(world_from_camera[:3, :3]).as_quat()
    position = world_from_camera[:3, 3]
    return {"position": {"x": float(position[0]), "y": float(position[1]), "z": float(position[2])},
            "orientation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}}


def header(frame_id: str) -> dict:
    """A header at time 0: an arrangement is a plan, not an observation; every message of a file shares it."""
    return {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id}


def pose_array(arrangement: Arrangement) -> dict:
    return {"header": header(WORLD), "poses": [pose(camera.world_from_camera) for camera in arrangement.cameras]}


def pose_stamped(camera: ExportedCamera) -> dict:
    return {"header": header(WORLD), "pose": pose(camera.world_from_camera)}


def camera_info(camera: ExportedCamera) -> dict:
    """sensor_msgs/CameraInfo: the pinhole of scene/camera_frame.intrinsics, no distortion."""
    k = np.asarray(camera.K, dtype=np.float64)
    return {"header": header(frame_of(camera.camera_id)), "height": camera.height_px, "width": camera.width_px,
            "distortion_model": "plumb_bob", "d": [0.0] * 5, "k": k.reshape(-1).tolist(),
            "r": np.eye(3).reshape(-1).tolist(), "p": np.hstack([k, np.zeros((3, 1))]).reshape(-1).tolist(),
            "binning_x": 0, "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


def transforms(arrangement: Arrangement) -> dict:
    """tf2_msgs/TFMessage: world to each camera's optical frame."""
    stamped = []
    for camera in arrangement.cameras:
        p = pose(camera.world_from_camera)
        stamped.append({"header": header(WORLD), "child_frame_id": frame_of(camera.camera_id),
                        "transform": {"translation": p["position"], "rotation": p["orientation"]}})
    return {"transforms": stamped}


def scene_markers(arrangement: Arrangement) -> dict:
    """visualization_msgs/MarkerArray: a triangle list of each target's facets, each facet in the colour
    of its camera count (viewer.palette.camera_counts), and one of every other object in grey."""
    scene = arrangement.problem.scene
    targets = scene.targets
    colours = palette.camera_counts(arrangement.counts) / 255.0
    markers = []
    for k, name in enumerate(targets.names):
        facets = np.flatnonzero(targets.face_target == k)
        corners = targets.vertices[targets.faces[facets]].reshape(-1, 3)
        rgba = [_colour(*colours[f], 1.0) for f in facets for _ in range(3)]
        markers.append(_triangles(len(markers), f"target/{name}", corners, rgba))
    for obj in scene.objects:
        if not obj.is_target:
            corners = np.asarray(obj.mesh.triangles, dtype=np.float64).reshape(-1, 3)
            markers.append(_triangles(len(markers), f"object/{obj.name}", corners, [_colour(*OCCLUDER_GREY)] * len(corners)))
    return {"markers": markers}


def _colour(r: float, g: float, b: float, a: float) -> dict:
    return {"r": float(r), "g": float(g), "b": float(b), "a": float(a)}


def _triangles(marker_id: int, namespace: str, corners: FloatArray, colours: list[dict]) -> dict:
    return {"header": header(WORLD), "ns": namespace, "id": marker_id, "type": TRIANGLE_LIST, "action": ADD,
            "pose": pose(np.eye(4)), "scale": {"x": 1.0, "y": 1.0, "z": 1.0}, "color": _colour(1.0, 1.0, 1.0, 1.0),
            "frame_locked": False, "points": [{"x": float(x), "y": float(y), "z": float(z)} for x, y, z in corners],
            "colors": colours}


def messages(arrangement: Arrangement) -> list[tuple[str, str, dict]]:
    """(topic, message type, message) of an arrangement, in the order a file holds them."""
    out = [("/tf_static", "tf2_msgs/msg/TFMessage", transforms(arrangement)),
           ("/vantage/camera_poses", "geometry_msgs/msg/PoseArray", pose_array(arrangement)),
           ("/vantage/scene", "visualization_msgs/msg/MarkerArray", scene_markers(arrangement))]
    for camera in arrangement.cameras:
        name = ros_name(camera.camera_id)
        out += [(f"/vantage/{name}/pose", "geometry_msgs/msg/PoseStamped", pose_stamped(camera)),
                (f"/vantage/{name}/camera_info", "sensor_msgs/msg/CameraInfo", camera_info(camera))]
    return out


def encoded(arrangement: Arrangement) -> list[tuple[str, bytes]]:
    """(topic, CDR payload with its encapsulation header, as rclpy serialises it) of each message."""
    from mcap_ros2._dynamic import serialize_dynamic  # the encoder mcap-ros2-support's own writer uses

    encoders, out = {}, []
    for topic, message_type, message in messages(arrangement):
        if message_type not in encoders:
            encoders[message_type] = serialize_dynamic(message_type, definition(message_type))[message_type]
        out.append((topic, encoders[message_type](message)))
    return out


def zenoh_key(topic: str) -> str:
    """The Zenoh key zenoh-bridge-ros2dds maps a ROS 2 topic to: the topic without its leading slash."""
    return topic.lstrip("/")


def publish(session, arrangement: Arrangement) -> int:
    """Put every message of the arrangement on its topic's Zenoh key (``session``: a zenoh.Session on the
    router a bridge to ROS 2 is attached to); how many were put."""
    payloads = encoded(arrangement)
    for topic, payload in payloads:
        session.put(zenoh_key(topic), payload)
    return len(payloads)


def write_mcap(path: str | Path, arrangement: Arrangement) -> None:
    """An MCAP file (ROS 2 profile, CDR) of the arrangement's messages, all at time 0."""
    from mcap_ros2.writer import Writer  # only where an MCAP is asked for

    with atomic_write(path, "wb") as stream:
        writer = Writer(stream)
        schemas = {}
        for topic, message_type, message in messages(arrangement):
            if message_type not in schemas:
                schemas[message_type] = writer.register_msgdef(message_type, definition(message_type))
            writer.write_message(topic, schemas[message_type], message, log_time=0, publish_time=0)
        writer.finish()
