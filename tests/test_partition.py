"""A living session across a partition, in network namespaces: hand-started agents on two hosts, one
host's link down for longer than a lease once all are ready, then back. Both sides negotiate on their
own while apart; back together, the lingering cameras greet each other and whoever is left in
conflict re-enters: the session ends with every camera final, no conflict, every view agreed."""
from __future__ import annotations

import os
import time

from conftest import HEAVY, ROOT
from launch.living import LatestReports
from launch.negotiation import build_result
from netns import Hosts
from protocol.transport import lease_for
from scene.problem import build_problem
from scene.scenario import load_scenario

PLANT = ROOT / "scenarios" / "plant_16.yaml"
CUT_S = 10.0


def _arrangement(problem, reports: LatestReports) -> dict:
    finals = reports.finals()
    return build_result(problem, problem.scenario, dict.fromkeys(finals), finals, [], True, 0.0)


def _settled(problem, reports: LatestReports, timeout_s: float) -> dict:
    """The arrangement once every camera reports final, none in conflict and every view agreed (waited
    for on the agents' own reports, up to ``timeout_s``); the last one seen otherwise."""
    deadline = time.monotonic() + timeout_s
    while True:
        reports.poll()
        result = _arrangement(problem, reports) if reports.all_in() else None
        done = result is not None and result["invariants"]["ok"] and all(
            a["status"] == "final" for a in result["agents"])
        if done or time.monotonic() > deadline:
            return result
        time.sleep(0.2)


@HEAVY  # 16 agents and a router on two cores: beside another such test, the returning host's rounds stalled
def test_a_host_cut_off_for_longer_than_a_lease_ends_in_one_arrangement(tmp_path):
    scenario = load_scenario(PLANT)
    problem = build_problem(scenario)
    problem.agents_tables()  # the cache the scene server reads too
    assert CUT_S > lease_for(scenario.spec.negotiation.liveness_timeout_s)
    ids = [camera.id for camera in scenario.cameras]
    on_b = [name for name in ids if name.startswith("cell4-")] + ["cell3-cam-4"]
    session, processes = "partition", []
    with Hosts(f"vp{os.getpid() % 10000}", ("r", "a", "b")) as hosts:  # without namespaces it skips at once
        try:
            endpoint = hosts.services("r", "a", PLANT, session, processes)
            agents = {name: hosts.process("b" if name in on_b else "a", name, "agent", "--scenario", str(PLANT),
                                          "--id", name, "--connect", endpoint, "--session", session,
                                          log=tmp_path / f"{name}.log")
                      for name in ids}
            processes += agents.values()
            for process in agents.values():
                process.wait_ready(120)
            hosts.link("b", up=False)
            reports = LatestReports(agents)
            deadline = time.monotonic() + CUT_S
            while time.monotonic() < deadline:  # the cut lasts its time; the reports are read meanwhile
                reports.poll()
                time.sleep(0.1)
            hosts.link("b", up=True)
            result = _settled(problem, reports, 180)
            assert all(process.popen.poll() is None for process in agents.values())  # they linger
        finally:
            for process in reversed(processes):
                process.stop()
    assert result is not None, "not every camera reported"
    assert result["invariants"]["ok"], result["invariants"]["violations"]
    assert all(agent["status"] == "final" for agent in result["agents"])
