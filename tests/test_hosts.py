"""Several hosts: the router in one network namespace, the agents in two others, joined by veth pairs;
the placement is the single-host one. Skips only where network namespaces cannot be made."""
from __future__ import annotations

import json
import os
import subprocess

import pytest

from launch.run import run
from launch.process import ChildProcess, vantage_command
from conftest import ROOT

SCENARIO = ROOT / "scenarios" / "multi_target_2cams.yaml"


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


class Hosts:
    """Namespaces ``<tag>r`` (router) and ``<tag>a``, ``<tag>b`` (agents), each agent host on its own link."""

    def __init__(self, tag: str):
        self.router, self.hosts = f"{tag}r", {"a": f"{tag}a", "b": f"{tag}b"}
        self.made: list[str] = []

    def __enter__(self) -> "Hosts":
        try:
            for name in (self.router, *self.hosts.values()):
                _ip("netns", "add", name)
                self.made.append(name)
                _ip("-n", name, "link", "set", "lo", "up")
            for k, (side, host) in enumerate(self.hosts.items(), start=1):
                near, far = f"v{side}r{os.getpid() % 10000}", f"v{side}h{os.getpid() % 10000}"
                _ip("link", "add", near, "netns", self.router, "type", "veth", "peer", "name", far, "netns", host)
                _ip("-n", self.router, "addr", "add", f"10.77.{k}.1/24", "dev", near)
                _ip("-n", host, "addr", "add", f"10.77.{k}.2/24", "dev", far)
                _ip("-n", self.router, "link", "set", near, "up")
                _ip("-n", host, "link", "set", far, "up")
        except (OSError, subprocess.CalledProcessError, subprocess.TimeoutExpired) as error:
            self.__exit__()
            detail = getattr(error, "stderr", b"") or b""
            pytest.skip(f"cannot create network namespaces here: {error} {detail.decode(errors='replace').strip()}")
        return self

    def __exit__(self, *exc) -> None:
        for name in reversed(self.made):  # deleting a namespace deletes its veth ends too
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)

    def router_address(self, side: str) -> str:
        return f"10.77.{list(self.hosts).index(side) + 1}.1"

    def process(self, namespace: str, name: str, *args: str) -> ChildProcess:
        return ChildProcess(["ip", "netns", "exec", namespace, *vantage_command(*args)], name)


def test_agents_on_two_hosts_reach_the_single_host_placement(tmp_path):
    session = "two-hosts"
    processes: list[ChildProcess] = []
    with Hosts(f"vt{os.getpid() % 10000}") as hosts:  # first: a machine without namespaces skips at once
        assert run(str(SCENARIO), out=str(tmp_path / "single"), casebase=str(tmp_path / "cb")) == 0
        single = {a["id"]: a["position"] for a in json.loads((tmp_path / "single" / "result.json").read_text())["agents"]}
        try:
            bus = hosts.process(hosts.router, "bus", "bus", "--listen", "tcp/0.0.0.0:0")
            processes.append(bus)
            port = bus.wait_ready(30).rsplit(":", 1)[1]
            endpoint = {side: f"tcp/{hosts.router_address(side)}:{port}" for side in hosts.hosts}
            server = hosts.process(hosts.hosts["a"], "scene-server", "scene-server", str(SCENARIO),
                                   "--connect", endpoint["a"], "--session", session)
            processes.append(server)
            server.wait_ready(120)
            agents = {camera: hosts.process(hosts.hosts[side], camera, "agent", "--scenario", str(SCENARIO), "--id",
                                            camera, "--connect", endpoint[side], "--session", session)
                      for camera, side in (("cam-1", "a"), ("cam-2", "b"))}
            processes += agents.values()
            finals = {camera: json.loads(process.wait_for("FINAL ", 120)[len("FINAL "):])
                      for camera, process in agents.items()}
        finally:
            for process in reversed(processes):
                process.stop()
    assert all(final["status"] == "final" for final in finals.values())
    assert {camera: final["position"] for camera, final in finals.items()} == single
