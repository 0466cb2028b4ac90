"""Several hosts: the router in one network namespace, the agents in two others, joined by veth pairs;
the placement is the single-host one. Skips only where network namespaces cannot be made."""
from __future__ import annotations

import json
import os

from launch.run import run
from launch.process import ChildProcess
from conftest import HEAVY, ROOT
from netns import Hosts

SCENARIO = ROOT / "scenarios" / "multi_target_2cams.yaml"


def test_agents_on_two_hosts_reach_the_single_host_placement(tmp_path):
    session = "two-hosts"
    processes: list[ChildProcess] = []
    with Hosts(f"vt{os.getpid() % 10000}", ("r", "a", "b")) as hosts:  # first: without namespaces it skips at once
        assert run(str(SCENARIO), out=str(tmp_path / "single"), casebase=str(tmp_path / "cb")) == 0
        single = {a["id"]: a["position"] for a in json.loads((tmp_path / "single" / "result.json").read_text())["agents"]}
        try:
            endpoint = hosts.services("r", "a", SCENARIO, session, processes)
            agents = {camera: hosts.process(side, camera, "agent", "--scenario", str(SCENARIO), "--id", camera,
                                            "--connect", endpoint, "--session", session)
                      for camera, side in (("cam-1", "a"), ("cam-2", "b"))}
            processes += agents.values()
            finals = {camera: json.loads(process.wait_for("FINAL ", 120)[len("FINAL "):])
                      for camera, process in agents.items()}
        finally:
            for process in reversed(processes):
                process.stop()
    assert all(final["status"] == "final" for final in finals.values())
    assert {camera: final["position"] for camera, final in finals.items()} == single


PLANT = ROOT / "scenarios" / "plant_16.yaml"
CELLS = 4
"""plant_16's work cells, a host each, with its router and its cell's four cameras."""


@HEAVY  # 16 agents and four routers
def test_a_router_on_each_of_four_hosts_reaches_the_one_router_placement(tmp_path):
    """Four hosts, each with its router (joined into one bus by ``vantage bus --connect``) and one work
    cell's cameras attached to it; the launcher on the first starts the scene server and its own cell,
    the others' agents are started by hand, in any order. Same placement and messages as on one router;
    result.json says which router each camera used and counts the deliveries that crossed between them."""
    session = "four-routers"
    hosts_of = tuple(f"h{k}" for k in range(1, CELLS + 1))
    processes: list[ChildProcess] = []
    with Hosts(f"vm{os.getpid() % 10000}", hosts_of) as hosts:  # first: without namespaces it skips at once
        assert run(str(PLANT), out=str(tmp_path / "single")) == 0
        single = json.loads((tmp_path / "single" / "result.json").read_text())
        try:
            first = hosts.process("h1", "bus-h1", "bus", "--listen", "tcp/0.0.0.0:0")
            processes.append(first)
            ports = {"h1": first.wait_ready(30).rsplit(":", 1)[1]}
            for host in hosts_of[1:]:
                bus = hosts.process(host, f"bus-{host}", "bus", "--listen", "tcp/0.0.0.0:0",
                                    "--connect", f"tcp/{hosts.address('h1')}:{ports['h1']}")
                processes.append(bus)
                ports[host] = bus.wait_ready(30).rsplit(":", 1)[1]
            # the hand-started cameras first: they wait for the scene server the launcher starts
            for k, host in enumerate(hosts_of[1:], start=2):
                processes += [hosts.process(host, f"cell{k}-cam-{i}", "agent", "--scenario", str(PLANT),
                                            "--id", f"cell{k}-cam-{i}", "--connect", f"tcp/127.0.0.1:{ports[host]}",
                                            "--session", session) for i in range(1, 5)]
            launcher = hosts.process("h1", "launcher", "run", str(PLANT), "--connect", f"tcp/127.0.0.1:{ports['h1']}",
                                     "--session", session, "--cameras", "cell1-*", "--out", str(tmp_path / "mesh"))
            processes.append(launcher)
            assert launcher.popen.wait(timeout=300) == 0
        finally:
            for process in reversed(processes):
                process.stop()
    mesh = json.loads((tmp_path / "mesh" / "result.json").read_text())
    assert mesh["converged"] and mesh["invariants"]["ok"]
    assert [(a["id"], a["position"], a["target"]) for a in mesh["agents"]] == \
        [(a["id"], a["position"], a["target"]) for a in single["agents"]]
    assert (mesh["rounds"], mesh["messages"]["by_type"]) == (single["rounds"], single["messages"]["by_type"])
    router_of = {a["id"]: a["router"] for a in mesh["agents"]}
    cells = [{router_of[f"cell{k}-cam-{i}"] for i in range(1, 5)} for k in range(1, CELLS + 1)]
    assert all(len(cell) == 1 for cell in cells) and len(set.union(*cells)) == CELLS == mesh["routers"]
    # plant_16's cells all neighbour one another: each broadcast reaches the three other routers
    broadcasts = sum(m["receiver"] == "*" for m in map(json.loads, (tmp_path / "mesh" / "trace.jsonl").open()))
    assert 3 * broadcasts <= mesh["messages"]["between_routers"] <= 3 * mesh["messages"]["total"]
    assert single["routers"] == 1 and single["messages"]["between_routers"] == 0
