"""vantage simulate: a simulation with faults is the same to the byte for the same seed, faults are
those of the scenario, bad options are one line. (That it agrees with real processes over Zenoh on every
bundled scenario is checked beside their real runs, in tests/test_negotiation.py.)"""
from __future__ import annotations

import json

import launcher
from conftest import ROOT, bundled, write_scenario


def _outcome(out) -> dict:
    result = json.loads((out / "result.json").read_text())
    return {"converged": result["converged"], "rounds": result["rounds"], "by_type": result["messages"]["by_type"],
            "placement": [(a["id"], a.get("position"), a.get("target"), a["status"]) for a in result["agents"]]}


def test_a_simulation_with_faults_is_the_same_to_the_byte_for_the_same_seed(tmp_path, capsys):
    data = bundled("multi_target_3cams")
    data["faults"] = [{"kind": "duplicate", "p": 0.1}, {"kind": "delay", "ms": [0, 30]},
                      {"kind": "pause", "agent": "cam-2", "round": 3, "seconds": 3.0}]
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


def test_lossy_reordering_links_never_end_on_a_wrong_arrangement(tmp_path, capsys):
    """The core under the simulator's worst: 30% of deliveries lost, latencies that reorder everything,
    duplicates, a pause. Every seed converges on an arrangement that passes the invariants (the placement
    of the fault-free run), or says it did not converge: never a wrong arrangement reported as final."""
    data = bundled("multi_target_3cams")
    data["faults"] = [{"kind": "duplicate", "p": 0.2}, {"kind": "pause", "agent": "cam-3", "round": 3, "seconds": 2.5}]
    scenario = str(write_scenario(tmp_path, data))
    converged = 0
    for seed in range(12):
        out, clean = tmp_path / f"seed{seed}", tmp_path / f"clean{seed}"
        assert launcher.main(["simulate", str(ROOT / "scenarios" / "multi_target_3cams.yaml"), "--seed", str(seed),
                              "--out", str(clean)]) == 0
        code = launcher.main(["simulate", scenario, "--drop", "0.3", "--latency-ms", "5,400", "--seed", str(seed),
                              "--out", str(out)])
        result = json.loads((out / "result.json").read_text())
        assert code in (0, 3) and result["converged"] == (code == 0)
        if code == 0:
            converged += 1
            assert result["invariants"]["ok"]
            assert _outcome(out)["placement"] == _outcome(clean)["placement"]
    assert converged >= 10


def test_trace_evaluate_export_and_replay_read_a_simulation_as_they_read_a_run(tmp_path, capsys):
    scenario = str(ROOT / "scenarios" / "multi_target_3cams.yaml")
    out = tmp_path / "sim"
    assert launcher.main(["simulate", scenario, "--mode", "coverage", "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["neighbours"] == {"min": 2, "median": 2.0, "max": 2}  # three cameras around one cell
    capsys.readouterr()
    assert launcher.main(["trace", str(out / "trace.jsonl")]) == 0
    assert capsys.readouterr().out.splitlines()[1].split()[1] == "FVL"
    assert launcher.main(["evaluate", scenario, str(out / "result.json")]) == 0
    assert json.loads(capsys.readouterr().out)["coverage"]["all"] == result["coverage"]["all"]
    assert launcher.main(["export", str(out / "result.json"), "--json", str(tmp_path / "cameras.json")]) == 0
    assert len(json.loads((tmp_path / "cameras.json").read_text())["cameras"]) == 3
    assert launcher.main(["replay", str(out / "trace.jsonl"), "--rrd", str(tmp_path / "replay.rrd")]) == 0
    assert (tmp_path / "replay.rrd").stat().st_size > 0
