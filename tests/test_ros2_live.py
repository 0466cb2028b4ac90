"""vantage run --ros2: the final arrangement on the Zenoh keys zenoh-bridge-ros2dds maps ROS 2 topics to,
received by a real rclpy subscriber through a small relay standing in for the bridge (a Zenoh subscriber
that publishes each payload, unchanged, on the ROS 2 topic)."""
from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
import zenoh

from conftest import ROOT
from launch.run import run
from protocol.transport import client_config, open_session

SCENARIO = ROOT / "scenarios" / "multi_target_3cams.yaml"
pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")  # rclpy's lark imports sre_parse


def test_an_rclpy_node_receives_the_runs_poses_through_a_relay(tmp_path, router):
    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CameraInfo

    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
    context = rclpy.context.Context()
    rclpy.init(context=context)
    relay = rclpy.create_node("vantage_relay", context=context)
    listener = rclpy.create_node("listener", context=context)
    publisher = relay.create_publisher(PoseArray, "/vantage/camera_poses", latched)
    received, infos, put = [], {}, threading.Event()
    listener.create_subscription(PoseArray, "/vantage/camera_poses", received.append, latched)

    def on_sample(sample: zenoh.Sample) -> None:
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        if key == "vantage/camera_poses":
            publisher.publish(payload)  # serialised CDR, as a bridge hands it on
            put.set()
        elif key.endswith("/camera_info"):
            infos[key] = deserialize_message(payload, CameraInfo)

    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(relay)
    executor.add_node(listener)
    try:
        with open_session(client_config(router), router) as session:
            subscribers = [session.declare_subscriber(key, on_sample) for key in ("vantage/camera_poses", "vantage/*/camera_info")]
            assert run(str(SCENARIO), out=str(tmp_path / "out"), connect=router, ros2=True) == 0
            deadline = time.monotonic() + 30
            while not (put.is_set() and received) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.1)
            for subscriber in subscribers:
                subscriber.undeclare()
    finally:
        executor.shutdown()
        relay.destroy_node()
        listener.destroy_node()
        rclpy.shutdown(context=context)
    agents = [a for a in json.loads((tmp_path / "out" / "result.json").read_text())["agents"] if "position" in a]
    assert received, "the rclpy subscriber got no poses"
    poses = received[-1].poses
    assert len(poses) == len(agents)
    for agent, pose in zip(agents, poses):
        assert np.allclose([pose.position.x, pose.position.y, pose.position.z], agent["position"])
    assert sorted(infos) == sorted(f"vantage/{a['id'].replace('-', '_')}/camera_info" for a in agents)


def test_ros2_needs_a_router_to_publish_on(tmp_path, capsys):
    import launcher

    assert launcher.main(["run", str(SCENARIO), "--ros2", "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--ros2" in error[0] and "--connect" in error[0]
    assert not (tmp_path / "out" / "result.json").exists()



def test_vantage_publish_puts_a_living_sessions_arrangement_as_ros2_messages(tmp_path, router):
    """vantage publish --session: the poses the lingering cameras answer for, as the same CDR messages,
    decoded by rclpy to the arrangement of the session's result.json."""
    import subprocess

    from geometry_msgs.msg import PoseArray
    from launch.process import ChildProcess, vantage_command
    from rclpy.serialization import deserialize_message

    out, stderr, session_id = tmp_path / "out", tmp_path / "stderr", "publish-test"
    launcher = ChildProcess(vantage_command("run", str(SCENARIO), "--stay", "--connect", router, "--session", session_id,
                                            "--out", str(out)), "run", stderr=stderr.open("w"))
    payloads = []
    try:
        deadline = time.monotonic() + 120
        while "the session stays" not in stderr.read_text():
            assert time.monotonic() < deadline and launcher.popen.poll() is None, stderr.read_text()
            time.sleep(0.1)
        with open_session(client_config(router), router) as session:
            subscriber = session.declare_subscriber("vantage/camera_poses", lambda s: payloads.append(s.payload.to_bytes()))
            done = subprocess.run(vantage_command("publish", str(SCENARIO), "--session", session_id, "--connect", router),
                                  capture_output=True, text=True, timeout=60)
            deadline = time.monotonic() + 10
            while not payloads and time.monotonic() < deadline:
                time.sleep(0.05)
            subscriber.undeclare()
        subprocess.run(vantage_command("stop", "--session", session_id, "--connect", router), timeout=60, check=True)
        assert launcher.popen.wait(60) == 0
    finally:
        launcher.stop()
    assert done.returncode == 0, done.stderr
    agents = json.loads((out / "result.json").read_text())["agents"]
    poses = deserialize_message(payloads[-1], PoseArray).poses
    assert np.allclose([[p.position.x, p.position.y, p.position.z] for p in poses], [a["position"] for a in agents])
