"""Faults: the router dies mid-negotiation."""
from __future__ import annotations

import json
import os
import signal
import time

import yaml
import zenoh

from agents.process import ChildProcess, vantage_command
from conftest import ROOT
from protocol.transport import client_config, free_endpoint
from registry.registry import list_agents

LIVENESS_S = 2.0


def test_router_death_ends_the_run_with_exit_4_and_a_result(tmp_path):
    data = yaml.safe_load((ROOT / "scenarios" / "multi_target_2cams.yaml").read_text())
    data["scene"]["file"] = str(ROOT / "scenarios" / data["scene"]["file"])
    data.setdefault("negotiation", {})["liveness_timeout_s"] = LIVENESS_S
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(yaml.safe_dump(data))
    endpoint = free_endpoint()
    bus = ChildProcess(vantage_command("bus", "--listen", endpoint, "--lease-s", str(LIVENESS_S)), "bus")
    run = None
    try:
        bus.wait_ready(30)
        run = ChildProcess(vantage_command("run", str(scenario), "--connect", endpoint, "--out", str(tmp_path / "out")),
                           "run", stderr=(tmp_path / "stderr").open("w"))
        with zenoh.open(client_config(endpoint)) as session:
            deadline = time.monotonic() + 120
            agents = []
            while len(agents) < 2 and time.monotonic() < deadline:
                agents = list_agents(session, timeout_s=0.5)
            assert len(agents) == 2
            # hold cam-2, so that the negotiation cannot end before the router goes
            os.kill(agents[1].pid, signal.SIGSTOP)
        bus.stop()
        gone = time.monotonic()
        code = run.popen.wait(3 * LIVENESS_S + 10.0)
        waited = time.monotonic() - gone
    finally:
        if run is not None:
            run.stop()
        bus.stop()
    assert code == 4, (tmp_path / "stderr").read_text()
    errors = [line for line in (tmp_path / "stderr").read_text().splitlines() if "error" in line]
    assert len(errors) == 1 and "lost the router" in errors[0]
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert not result["converged"]
    statuses = {agent["id"]: agent["status"] for agent in result["agents"]}
    assert statuses["cam-1"] == "stopped" and statuses["cam-2"] == "failed"
    assert "position" in result["agents"][0]  # the best arrangement cam-1 held
    assert waited < 3 * LIVENESS_S, f"the run ended {waited:.1f} s after the router died"
