"""Faults: the router dies mid-negotiation."""
from __future__ import annotations

import json
import os
import signal
import threading
import time

import psutil
import yaml
import zenoh

from agents.process import ChildProcess, vantage_command
from conftest import ROOT
from protocol.transport import client_config, free_endpoint

LIVENESS_S = 2.0


def _agent_pid(launcher: ChildProcess, camera_id: str) -> int:
    for child in psutil.Process(launcher.pid).children(recursive=True):
        command = child.cmdline()
        if "agent" in command and camera_id in command:
            return child.pid
    raise LookupError(camera_id)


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
            senders, stopped = set(), threading.Event()

            def on_message(sample):
                wire = json.loads(sample.payload.to_bytes())
                if wire["type"] != "FVL":
                    return
                senders.add(wire["sender"])
                if wire["sender"] == "cam-2" and not stopped.is_set():
                    # hold cam-2 right after its first status: round 1 cannot complete before the router goes
                    os.kill(_agent_pid(run, "cam-2"), signal.SIGSTOP)
                    stopped.set()

            subscriber = session.declare_subscriber("vantage/*/msg/**", on_message)
            deadline = time.monotonic() + 120
            while not (stopped.is_set() and "cam-1" in senders) and time.monotonic() < deadline:
                time.sleep(0.01)
            subscriber.undeclare()
            assert stopped.is_set() and "cam-1" in senders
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
