"""End-to-end runs of real agent processes over Zenoh: every bundled scenario converges, the placement
obeys the invariants, and the simulator (vantage simulate) gives the same placement, rounds and message
counts; the same seed gives the same outcome whatever the start order and timing."""
from __future__ import annotations

import json

import numpy as np
import pytest

import launcher
from launch.run import run
from protocol.trace import counts, negotiation_messages
from conftest import HEAVY, ROOT, bundled, write_scenario
from scene.conflict import conflict
from scene.evaluation import Placement, evaluate
from scene.problem import build_problem
from scene.scenario import load_scenario, scenario_files

SCENARIOS = scenario_files(ROOT / "scenarios")
SIXTEEN = ("cell_16cams", "plant_16")
"""Scenarios of 16 agents: run one at a time (conftest.HEAVY)."""


def read(out):
    return json.loads((out / "result.json").read_text()), (out / "trace.jsonl").read_text().splitlines()


@pytest.mark.parametrize("mode", ["thesis", "coverage"])
@pytest.mark.parametrize("path", [pytest.param(p, marks=HEAVY) if p.stem in SIXTEEN else p for p in SCENARIOS],
                         ids=[p.stem for p in SCENARIOS])
def test_bundled_scenario_negotiates(path, mode, tmp_path, capsys, shared_bus):
    assert run(str(path), out=str(tmp_path), mode=mode, seed=3, connect=shared_bus) == 0
    result, trace = read(tmp_path)
    assert result["converged"] and result["seed"] == 3 and result["utility_mode"] == mode
    assert result["invariants"] == {"ok": True, "violations": []}
    scenario = load_scenario(path, mode=mode)
    problem = build_problem(scenario)
    agents = result["agents"]
    assert [a["id"] for a in agents] == [c.id for c in scenario.cameras]
    assert all(a["status"] == "final" for a in agents)
    # no two final positions conflict
    cameras = {c.id: c for c in scenario.cameras}
    for i, a in enumerate(agents):
        for b in agents[i + 1:]:
            assert not conflict(a["position"], b["position"], cameras[a["id"]].body_radius,
                                cameras[b["id"]].body_radius, scenario.utility.min_separation)
    # each final position is a feasible candidate of its camera
    for agent in agents:
        candidates = problem.model_of(cameras[agent["id"]]).candidates
        assert np.min(np.linalg.norm(candidates - agent["position"], axis=1)) < 1e-9
    # the coverage reported equals vantage evaluate of the same file
    capsys.readouterr()
    assert launcher.main(["evaluate", str(path), str(tmp_path / "result.json")]) == 0
    evaluated = json.loads(capsys.readouterr().out)
    assert evaluated["coverage"] == pytest.approx(result["coverage"])
    if mode == load_scenario(path).utility.mode:  # evaluate reads utility.mode from the file
        assert evaluated["global_utility"] == pytest.approx(result["global_utility"])
    # messages: the trace holds exactly the counted messages
    assert len(trace) == result["messages"]["total"]
    assert sum(sum(a["messages_sent"].values()) for a in agents) == result["messages"]["total"]
    if mode == "coverage":
        # never below the coverage of the agents' first (selfish) choices
        first = {}
        for line in trace:
            message = json.loads(line)
            if message["type"] == "FVL" and message["sender"] not in first:
                first[message["sender"]] = Placement(message["sender"], tuple(message["content"]["position"]),
                                                     message["content"]["target"])
        selfish = evaluate(problem, list(first.values()))["coverage"]["all"]
        assert result["coverage"]["all"] >= selfish - 1e-12
        # the certificate: a bound no lower than what was reached, and the gap between them
        assert result["bound"] >= result["coverage"]["all"] - 1e-9
        assert result["gap"] == pytest.approx(1 - result["coverage"]["all"] / result["bound"], abs=1e-6)
    # the simulator, on the same scenario and seed, agrees with the real processes
    assert launcher.main(["simulate", str(path), "--mode", mode, "--seed", "3", "--out", str(tmp_path / "sim")]) == 0
    simulated = read(tmp_path / "sim")
    assert simulated[0]["simulated"] is True and placement_and_counts(*simulated) == placement_and_counts(result, trace)


def placement_and_counts(result: dict, trace: list[str]) -> tuple:
    """Each camera's place and negotiation messages by type (PINGs and their ACKs aside: a loaded
    machine's), the run's by type, and its rounds."""
    by_type, by_agent = counts(negotiation_messages([json.loads(line) for line in trace]))
    return ([(a["id"], a["position"], a["target"], dict(by_agent.get(a["id"], {}))) for a in result["agents"]],
            dict(by_type), result["rounds"])


@pytest.mark.parametrize("mode", ["thesis", "coverage"])
def test_same_seed_same_outcome_whatever_the_timing(mode, tmp_path, shared_bus, capsys):
    """Real processes started in reverse order at random moments, and simulations whose latencies reorder
    the messages every way (jitter up to 50 times the mean): one outcome. The simulator's orders stand
    for the many a loaded machine gives (they were three real runs, slower and fewer orders). The real
    processes' start order and moments are the launcher's, whatever the mode: one real run, in coverage
    mode; in thesis mode the simulations meet the plain one (that it is the real run's is
    test_bundled_scenario_negotiates[multi_target_3cams-thesis])."""
    scenario = str(ROOT / "scenarios" / "multi_target_3cams.yaml")
    if mode == "coverage":
        rng = np.random.default_rng(11)
        delays = {f"cam-{i}": float(rng.uniform(0, 1)) for i in (1, 2, 3)}
        assert run(scenario, out=str(tmp_path / "first"), mode=mode, reverse=True, start_delays=delays,
                   connect=shared_bus) == 0
    else:
        assert launcher.main(["simulate", scenario, "--mode", mode, "--out", str(tmp_path / "first")]) == 0
    outcomes = [placement_and_counts(*read(tmp_path / "first"))]
    for k, latency in enumerate(["1", "10,500", "2,100"]):
        out = tmp_path / f"sim{k}"
        assert launcher.main(["simulate", scenario, "--mode", mode, "--latency-ms", latency, "--out", str(out)]) == 0
        outcomes.append(placement_and_counts(*read(out)))
    assert all(outcome == outcomes[0] for outcome in outcomes)


def test_trace_table(tmp_path, capsys):
    scenario = str(ROOT / "scenarios" / "multi_target_2cams.yaml")
    assert run(scenario, out=str(tmp_path)) == 0
    capsys.readouterr()
    assert launcher.main(["trace", str(tmp_path / "trace.jsonl")]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[0].split()[:4] == ["line", "type", "from", "to"]
    kinds = [row.split()[1] for row in rows[1:]]
    assert kinds[0] == "FVL" and kinds.count("TERM") == 2
    # collapsed: no row repeats the previous row of its sender and type (an RNR is always shown), and
    # the repeated statuses of this run (FPs of a camera that stays, TERM's copies) are left out
    previous: dict[tuple[str, str], list[str]] = {}
    for row in rows[1:]:
        _, kind, sender, _, *data = row.split()
        assert kind == "RNR" or previous.get((sender, kind)) != data, row
        previous[(sender, kind)] = data
    assert len(rows) - 1 < len(read(tmp_path)[1])


def test_bad_input_starts_nothing(factory, tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("name: x\nscene: {file: none.obj}\ncameras: []\n")
    assert launcher.main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()


def test_run_joins_an_existing_router(router, tmp_path):
    """With --connect the run starts no router of its own and negotiates through the given one."""
    assert run(str(ROOT / "scenarios" / "cube_two_cameras.yaml"), out=str(tmp_path), connect=router) == 0
    assert read(tmp_path)[0]["converged"]


def test_max_rounds_stops_with_exit_3_a_result_and_the_reason(tmp_path, capsys):
    data = bundled("multi_target_3cams")
    data["negotiation"] = {"max_rounds": 2}
    path = write_scenario(tmp_path, data, "short.yaml")
    assert run(str(path), out=str(tmp_path / "out")) == 3
    result, _ = read(tmp_path / "out")
    assert not result["converged"] and all(a["status"] == "stopped" for a in result["agents"])
    assert result["coverage"]["all"] > 0 and result["rounds"] <= 2
    reason = [line for line in capsys.readouterr().err.splitlines() if line.startswith("vantage: not converged")]
    assert len(reason) == 1 and "3 of 3 agents stopped at negotiation.max_rounds (2)" in reason[0], reason


def test_sigterm_to_the_launcher_stops_every_child(tmp_path):
    import signal
    import subprocess
    import time

    import psutil

    from launch.process import vantage_command

    launcher_process = subprocess.Popen(vantage_command("run", str(ROOT / "scenarios" / "cell_16cams.yaml"), "--out",
                                                        str(tmp_path / "out")), stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        parent = psutil.Process(launcher_process.pid)
        deadline = time.monotonic() + 120
        # bus, agent template, and the scene server and an agent forked from the template
        while len(parent.children(recursive=True)) < 4 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert len(parent.children(recursive=True)) >= 4
        children = parent.children(recursive=True)
        launcher_process.send_signal(signal.SIGTERM)
        assert launcher_process.wait(30) == 143
        gone, alive = psutil.wait_procs(children, timeout=10)
        assert not alive
    finally:
        if launcher_process.poll() is None:
            launcher_process.kill()
