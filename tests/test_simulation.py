"""vantage simulate: the negotiation cores of every camera on one virtual clock agree with real processes
over Zenoh, and a simulation with faults is the same to the byte for the same seed."""
from __future__ import annotations

import json

import pytest

import launcher
from conftest import HEAVY, ROOT, bundled, write_scenario
from launch.run import run
from scene.scenario import scenario_files

INSPECTIONS = [path for path in scenario_files(ROOT / "scenarios") if "task: search" not in path.read_text()]
CASES = [pytest.param(path, mode, id=f"{path.stem}-{mode}", marks=[HEAVY] if path.stem == "cell_16cams" else [])
         for path in INSPECTIONS for mode in ("thesis", "coverage")]


def _outcome(out) -> dict:
    result = json.loads((out / "result.json").read_text())
    return {"converged": result["converged"], "rounds": result["rounds"], "by_type": result["messages"]["by_type"],
            "placement": [(a["id"], a.get("position"), a.get("target"), a["status"]) for a in result["agents"]]}


@pytest.mark.parametrize("path,mode", CASES)
def test_the_simulator_agrees_with_a_real_run(path, mode, tmp_path, shared_bus, capsys):
    assert run(str(path), out=str(tmp_path / "real"), mode=mode, casebase=str(tmp_path / "cb"), connect=shared_bus) == 0
    assert launcher.main(["simulate", str(path), "--mode", mode, "--out", str(tmp_path / "sim")]) == 0
    assert _outcome(tmp_path / "sim") == _outcome(tmp_path / "real")
    simulated = json.loads((tmp_path / "sim" / "result.json").read_text())
    assert simulated["simulated"] is True and simulated["invariants"]["ok"]
    assert simulated["virtual_negotiation_time_s"] > 0 and simulated["wall_time_s"] > 0


def test_a_simulation_with_faults_is_the_same_to_the_byte_for_the_same_seed(tmp_path, capsys):
    data = bundled("multi_target_3cams")
    data["faults"] = [{"kind": "duplicate", "p": 0.1}, {"kind": "delay", "ms": [0, 30]},
                      {"kind": "pause", "agent": "cam-2", "round": 2, "seconds": 3.0}]
    scenario = str(write_scenario(tmp_path, data))
    for name in ("first", "second"):
        assert launcher.main(["simulate", scenario, "--drop", "0.2", "--latency-ms", "5,3", "--seed", "4",
                              "--out", str(tmp_path / name)]) == 0
    assert (tmp_path / "first" / "trace.jsonl").read_bytes() == (tmp_path / "second" / "trace.jsonl").read_bytes()
    first, second = (json.loads((tmp_path / n / "result.json").read_text()) for n in ("first", "second"))
    first.pop("wall_time_s"), second.pop("wall_time_s")
    assert first == second
    assert first["messages"]["liveness"] > 0  # the drops were repaired by pulls, as agents do
    assert _outcome(tmp_path / "first")["placement"] == [
        (a["id"], a["position"], a["target"], "final") for a in first["agents"]]


def test_another_seed_meets_other_faults(tmp_path, capsys):
    scenario = str(ROOT / "scenarios" / "multi_target_3cams.yaml")
    traces = []
    for seed in (4, 5):
        assert launcher.main(["simulate", scenario, "--drop", "0.3", "--seed", str(seed), "--out", str(tmp_path / str(seed))]) == 0
        traces.append((tmp_path / str(seed) / "trace.jsonl").read_bytes())
    assert traces[0] != traces[1]


def test_a_killed_camera_is_dropped_and_the_others_finish(tmp_path, capsys):
    data = bundled("multi_target_3cams")
    data["faults"] = [{"kind": "kill", "agent": "cam-2", "round": 2}]
    assert launcher.main(["simulate", str(write_scenario(tmp_path, data)), "--out", str(tmp_path / "out")]) == 0
    statuses = {a["id"]: a["status"] for a in json.loads((tmp_path / "out" / "result.json").read_text())["agents"]}
    assert statuses == {"cam-1": "final", "cam-2": "failed", "cam-3": "final"}


def test_bad_simulation_options_are_one_line(capsys):
    for options in (["--drop", "1.5"], ["--latency-ms", "-3"], ["--latency-ms", "1,2,3"]):
        assert launcher.main(["simulate", str(ROOT / "scenarios" / "cube_two_cameras.yaml"), *options]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and options[0] in lines[0]
