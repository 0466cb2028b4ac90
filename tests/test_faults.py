"""Faults: lost, late and repeated messages; an agent killed mid-negotiation; the router dying."""
from __future__ import annotations

import json
import os
import signal
import threading
import time

import zenoh

import launcher
from launch.run import run
from launch.process import ChildProcess, start_bus, vantage_command
from conftest import HEAVY, ROOT, agent_processes, bundled, write_scenario
from protocol import keys
from protocol.transport import client_config, lease_for
from planning.instance import instance_of
from planning.optimum import solve_coverage
from scene.problem import build_problem
from scene.scenario import load_scenario

LIVENESS_S = 2.0


def _scenario_with(tmp_path, name: str, faults: list[dict], **negotiation) -> str:
    data = bundled(name)
    data["faults"] = faults
    data.setdefault("negotiation", {}).update(negotiation)
    return str(write_scenario(tmp_path, data, f"{name}-faults.yaml"))


def _placement(out) -> dict:
    result = json.loads((out / "result.json").read_text())
    return {a["id"]: (a.get("position"), a.get("target"), a["status"]) for a in result["agents"]}


def _simulated(scenario: str, out, *options: str):
    """``out`` once the fault-free negotiation of ``scenario`` is simulated there: the reference a real run
    with faults must meet (that a simulation and a real run agree is tests/test_negotiation.py's; a
    real reference run cost each of these tests 5-15 s)."""
    assert launcher.main(["simulate", scenario, "--mode", "coverage", "--out", str(out), *options]) == 0
    return out


def test_loss_delay_and_duplication_leave_the_placement_as_it_is(tmp_path, shared_bus):
    """The bus's own faults (protocol/faults.py): dropped, copied and delayed messages of real processes
    change nothing. (A real run of single_target_3cams as well tested the protocol's repairs once more:
    they are tests/test_negotiation_core.py's, on both scenarios.)"""
    name = "multi_target_3cams"
    lossy = [{"kind": "drop", "p": 0.05}, {"kind": "duplicate", "p": 0.05}, {"kind": "delay", "ms": [0, 80]}]
    clean = _simulated(str(ROOT / "scenarios" / f"{name}.yaml"), tmp_path / "clean")
    assert run(_scenario_with(tmp_path, name, lossy), out=str(tmp_path / "lossy"), mode="coverage",
               casebase=str(tmp_path / "cb-lossy"), connect=shared_bus) == 0
    assert _placement(tmp_path / "lossy") == _placement(clean)
    dropped = json.loads((tmp_path / "lossy" / "result.json").read_text())["messages"]["dropped"]
    assert dropped["duplicate"] > 0  # duplicates and retransmissions arrived and were set aside


def test_a_killed_agent_is_dropped_and_the_others_renegotiate(tmp_path):
    scenario = _scenario_with(tmp_path, "multi_target_3cams", [{"kind": "kill", "agent": "cam-2", "round": 2},
                                                               {"kind": "restart-scene-server", "round": 1}])
    assert run(scenario, out=str(tmp_path / "out"), mode="coverage") == 0
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    statuses = {a["id"]: a["status"] for a in result["agents"]}
    assert statuses == {"cam-1": "final", "cam-2": "failed", "cam-3": "final"}
    survivors = build_problem(load_scenario(ROOT / "scenarios" / "multi_target_3cams.yaml", agents=2, mode="coverage"))
    best = solve_coverage(instance_of(survivors)).share
    assert result["coverage"]["all"] >= 0.95 * best


@HEAVY  # timed: never beside a 16-agent run
def test_router_death_ends_the_run_with_exit_4_and_a_result(tmp_path):
    scenario = _scenario_with(tmp_path, "multi_target_2cams", [], liveness_timeout_s=LIVENESS_S)
    # the lease a run's own router gets: cam-2, held below, keeps its token until the router is gone
    bus, endpoint = start_bus("--lease-s", str(lease_for(LIVENESS_S)))
    launcher_process = None
    try:
        command = vantage_command("run", scenario, "--connect", endpoint, "--out", str(tmp_path / "out"))
        launcher_process = ChildProcess(command, "run", stderr=(tmp_path / "stderr").open("w"))
        with zenoh.open(client_config(endpoint)) as session:
            senders, stopped = set(), threading.Event()

            def on_message(sample):
                wire = json.loads(sample.payload.to_bytes())
                if wire["type"] != "FVL":
                    return
                senders.add(wire["sender"])
                if wire["sender"] == "cam-2" and not stopped.is_set():
                    # hold cam-2 right after its first status: round 1 cannot complete before the router goes
                    os.kill(agent_processes(launcher_process.pid)["cam-2"].pid, signal.SIGSTOP)
                    stopped.set()

            subscriber = session.declare_subscriber("vantage/*/msg/**", on_message)
            deadline = time.monotonic() + 120
            while not (stopped.is_set() and "cam-1" in senders) and time.monotonic() < deadline:
                time.sleep(0.01)
            subscriber.undeclare()
            assert stopped.is_set() and "cam-1" in senders
        bus.stop()
        gone = time.monotonic()
        code = launcher_process.popen.wait(3 * LIVENESS_S + 10.0)
        waited = time.monotonic() - gone
    finally:
        if launcher_process is not None:
            launcher_process.stop()
        bus.stop()
    assert code == 4, (tmp_path / "stderr").read_text()
    errors = [line for line in (tmp_path / "stderr").read_text().splitlines() if "error" in line]
    assert len(errors) == 1 and "lost the router" in errors[0]
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    assert not result["converged"]
    statuses = {agent["id"]: agent["status"] for agent in result["agents"]}
    assert statuses["cam-1"] == "stopped" and statuses["cam-2"] == "failed"
    assert "position" in result["agents"][0]  # the best arrangement cam-1 held
    # the launcher noticed (a liveness timeout) and told its agents (SIGUSR1): the live one says so, instead of
    # waiting out its own patience for the router (3 leases, 18 s here; the whole end took 4-8.4 s
    # with a 16-agent run beside it on 2 cores)
    assert "(its launcher says it is gone)" in (tmp_path / "out" / "logs" / "cam-1.log").read_text()
    assert waited < 3 * lease_for(LIVENESS_S), f"the launcher ended {waited:.1f} s after the router died"


@HEAVY
def test_a_camera_joining_a_running_session_is_taken_in(tmp_path, router):
    # a stop of cam-2 the moment it registers keeps the session running while cam-3 starts, however loaded
    # the machine is (stopping it on its first FVL raced the whole negotiation): round 0 waits for cam-2
    scenario = _scenario_with(tmp_path, "multi_target_2cams", [], liveness_timeout_s=5.0)
    session_id = "join-test"
    command = vantage_command("run", scenario, "--connect", router, "--session", session_id, "--mode", "coverage",
                              "--out", str(tmp_path / "out"))
    launcher_process = ChildProcess(command, "run", stderr=(tmp_path / "stderr").open("w"))
    joiner = None
    try:
        with zenoh.open(client_config(router)) as session:
            first = threading.Event()

            def on_token(sample):
                if sample.kind == zenoh.SampleKind.PUT and str(sample.key_expr).endswith("/cam-2") and not first.is_set():
                    os.kill(agent_processes(launcher_process.pid)["cam-2"].pid, signal.SIGSTOP)
                    first.set()

            subscriber = session.liveliness().declare_subscriber(keys.alive(session_id), on_token)
            assert first.wait(120)
            subscriber.undeclare()
        joiner = ChildProcess(vantage_command("agent", "--scenario", scenario, "--agents", "3", "--id", "cam-3",
                                              "--connect", router, "--session", session_id, "--mode", "coverage",
                                              "--join"), "cam-3")
        joiner.wait_ready(120)
        os.kill(agent_processes(launcher_process.pid)["cam-2"].pid, signal.SIGCONT)
        final = json.loads(joiner.wait_for("FINAL ", 60)[len("FINAL "):])
        assert launcher_process.popen.wait(60) == 0, (tmp_path / "stderr").read_text()
    finally:
        for process in (joiner, launcher_process):
            if process is not None:
                process.stop()
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    agents = {a["id"]: a for a in result["agents"]}
    assert set(agents) == {"cam-1", "cam-2", "cam-3"} and all(a["status"] == "final" for a in agents.values())
    assert agents["cam-3"]["position"] == final["position"]
    assert result["coverage"]["all"] > 0


def _positions(out) -> dict[str, list[float]]:
    return {a["id"]: a["position"] for a in json.loads((out / "result.json").read_text())["agents"]}


@HEAVY  # timed: the pause must outlast the lease as the others see it
def test_an_agent_paused_longer_than_the_lease_is_waited_for(tmp_path, shared_bus):
    """SIGSTOP cam-4 of 4 for 7 s from its round 1 (the lease is 6 s; it stops itself, the launcher resumes
    it: paused after 1 s, an idle machine had finished first): its token goes, but its process lives, so the
    others wait for it instead of dropping it, and the run ends on the arrangement of the run without it.
    (16 cameras before: the launcher's vouching is the same for 4, and the protocol's re-admission is
    tests/test_negotiation_core.py's.)"""
    clean = _simulated(str(ROOT / "scenarios" / "multi_target_3cams.yaml"), tmp_path / "clean", "--agents", "4")
    scenario = _scenario_with(tmp_path, "multi_target_3cams",
                              [{"kind": "pause", "agent": "cam-4", "round": 1, "seconds": 7.0}])
    code = run(scenario, agents=4, mode="coverage", out=str(tmp_path / "out"), connect=shared_bus)
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    logs = "".join(p.read_text() for p in (tmp_path / "out" / "logs").glob("cam-*.log"))
    assert "REACHABLE cam-4 again" in logs and "LOST cam-4" not in logs  # its token went: the pause was real
    assert code == 0 and result["invariants"] == {"ok": True, "violations": []}
    assert _positions(tmp_path / "out") == _positions(clean)


def test_a_partitioned_agent_is_waited_for(tmp_path, shared_bus):
    """cam-2's link to the router cut for 10 s (longer than the 6 s lease) after round 1: both sides lose
    the other's tokens; nobody ends without it, and the run ends on the placement of the run without the cut."""
    clean = _simulated(str(ROOT / "scenarios" / "multi_target_3cams.yaml"), tmp_path / "clean")
    scenario = _scenario_with(tmp_path, "multi_target_3cams",
                              [{"kind": "partition", "agent": "cam-2", "round": 1, "seconds": 10.0}])
    code = run(scenario, mode="coverage", out=str(tmp_path / "out"), casebase=str(tmp_path / "cb"), connect=shared_bus)
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    logs = {p.stem: p.read_text() for p in (tmp_path / "out" / "logs").glob("cam-*.log")}
    assert "REACHABLE cam-2 again" in logs["cam-1"] and "REACHABLE cam-2 again" in logs["cam-3"]
    assert code == 0 and result["invariants"] == {"ok": True, "violations": []}
    assert _positions(tmp_path / "out") == _positions(clean)


def test_round_0_waits_for_cameras_the_launcher_is_still_starting(tmp_path, shared_bus):
    """Start barrier: cam-3 is spawned 4 s after the others, far past start_timeout_s (1 s); as the
    launcher reports it starting, round 0 waits for it, and the run is the undelayed one."""
    scenario = _scenario_with(tmp_path, "multi_target_3cams", [], start_timeout_s=1.0)
    assert run(scenario, mode="coverage", out=str(tmp_path / "late"), connect=shared_bus,
               start_delays={"cam-3": 4.0}) == 0
    prompt = _simulated(scenario, tmp_path / "prompt")
    late = [json.loads(line) for line in (tmp_path / "late" / "trace.jsonl").read_text().splitlines()]
    assert {m["sender"] for m in late if m["type"] == "FVL" and m["round"] == 0} == {"cam-1", "cam-2", "cam-3"}
    assert "JOINED" not in "".join(p.read_text() for p in (tmp_path / "late" / "logs").glob("cam-*.log"))
    assert _placement(tmp_path / "late") == _placement(prompt)


def _scripted_drops(out) -> dict[str, list[str]]:
    """Each agent's negotiation messages its injected faults dropped, as its debug log names them."""
    return {log.stem: sorted(line.split(": fault: dropped ", 1)[1] for line in log.read_text().splitlines()
                             if ": fault: dropped " in line)
            for log in sorted((out / "logs").glob("cam-*.log"))}


@HEAVY  # loads the machine on purpose
def test_a_seed_drops_the_same_messages_on_a_quiet_and_a_loaded_machine(tmp_path, shared_bus, monkeypatch):
    import sys

    from launch.process import stop_all

    scenario = _scenario_with(tmp_path, "multi_target_3cams", [{"kind": "drop", "p": 0.15}])
    monkeypatch.setenv("VANTAGE_LOG", "debug")
    assert run(scenario, out=str(tmp_path / "quiet"), casebase=str(tmp_path / "cb1"), connect=shared_bus) == 0
    burners = [ChildProcess([sys.executable, "-c", "while True: pass"], f"burner-{k}") for k in range(2)]
    try:
        assert run(scenario, out=str(tmp_path / "loaded"), casebase=str(tmp_path / "cb2"), connect=shared_bus) == 0
    finally:
        stop_all(burners)
    quiet = _scripted_drops(tmp_path / "quiet")
    assert sum(map(len, quiet.values())) > 0
    assert _scripted_drops(tmp_path / "loaded") == quiet
    assert _placement(tmp_path / "loaded") == _placement(tmp_path / "quiet")
