"""Hosts in network namespaces on one switch, for tests of Vantage across machines: nothing between the
hosts but the network, and a host's link can go down and come back."""
from __future__ import annotations

import subprocess

import pytest

from launch.process import ChildProcess, vantage_command


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


class Hosts:
    """Network namespaces ``<tag><name>`` on one switch (a bridge in a namespace of its own), the k-th
    of ``names`` at 10.77.0.k: hosts with nothing between them but the network."""

    def __init__(self, tag: str, names: tuple[str, ...]):
        self.switch = f"{tag}sw"
        self.hosts = {name: f"{tag}{name}" for name in names}
        self.made: list[str] = []

    def __enter__(self) -> "Hosts":
        try:
            for name in (self.switch, *self.hosts.values()):
                _ip("netns", "add", name)
                self.made.append(name)
                _ip("-n", name, "link", "set", "lo", "up")
            _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
            _ip("-n", self.switch, "link", "set", "br0", "up")
            for k, host in enumerate(self.hosts.values(), start=1):
                _ip("link", "add", f"p{k}", "netns", self.switch, "type", "veth", "peer", "name", "eth0", "netns", host)
                _ip("-n", self.switch, "link", "set", f"p{k}", "master", "br0", "up")
                _ip("-n", host, "addr", "add", f"10.77.0.{k}/24", "dev", "eth0")
                _ip("-n", host, "link", "set", "eth0", "up")
        except (OSError, subprocess.CalledProcessError, subprocess.TimeoutExpired) as error:
            self.__exit__()
            detail = getattr(error, "stderr", b"") or b""
            pytest.skip(f"cannot create network namespaces here: {error} {detail.decode(errors='replace').strip()}")
        return self

    def __exit__(self, *exc) -> None:
        for name in reversed(self.made):  # deleting a namespace deletes its veth ends too
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)

    def address(self, name: str) -> str:
        return f"10.77.0.{list(self.hosts).index(name) + 1}"

    def process(self, name: str, label: str, *args: str, log=None) -> ChildProcess:
        """``vantage args`` on host ``name`` (its stdout and stderr to ``log``, if given)."""
        return ChildProcess(["ip", "netns", "exec", self.hosts[name], *vantage_command(*args)], label, log=log)

    def services(self, router: str, server: str, scenario, session: str, processes: list) -> str:
        """A router on host ``router`` and the session's scene server on host ``server`` (both put in
        ``processes``, to be stopped), ready; the router's endpoint."""
        bus = self.process(router, "bus", "bus", "--listen", "tcp/0.0.0.0:0")
        processes.append(bus)
        endpoint = f"tcp/{self.address(router)}:{bus.wait_ready(30).rsplit(':', 1)[1]}"
        scene_server = self.process(server, "scene-server", "scene-server", str(scenario), "--connect", endpoint,
                                    "--session", session)
        processes.append(scene_server)
        scene_server.wait_ready(120)
        return endpoint

    def link(self, name: str, up: bool) -> None:
        """Take host ``name``'s link to the switch down, or bring it back."""
        _ip("-n", self.switch, "link", "set", f"p{list(self.hosts).index(name) + 1}", "up" if up else "down")
