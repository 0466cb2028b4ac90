"""The features, evaluate and greedy commands on the analytic cube."""
from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest

import launcher
from protocol.exits import EXIT_BROKEN_PIPE
from conftest import ROOT, base_scenario, CUBE_FACES, CUBE_VERTICES


def test_help_works_both_ways():
    for command in ([sys.executable, str(ROOT / "launcher.py"), "--help"], [str(ROOT / ".venv" / "bin" / "vantage"), "--help"]):
        done = subprocess.run(command, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0 and "features" in done.stdout and "evaluate" in done.stdout


def test_help_lists_run_first_then_planning_then_services(capsys):
    assert launcher.main(["--help"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines() if line.startswith("    ")
              and not line.startswith("     ")]
    assert listed[0] == "run"
    services = [listed.index(verb) for verb in ("bus", "registry", "scene-server", "agent")]
    planning = [listed.index(verb) for verb in ("trace", "replay", "evaluate", "features", "greedy", "optimum")]
    assert max(planning) < min(services)


def test_version_is_the_project_version(capsys):
    import tomllib

    assert launcher.main(["--version"]) == 0
    expected = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert capsys.readouterr().out.strip() == f"vantage {expected}"


@pytest.mark.parametrize("translate, expected", [
    (["--translate", "-0.4,0.3,0"], (-0.4, 0.3, 0.0)), (["--translate=-1,-2,-3"], (-1.0, -2.0, -3.0)),
    (["--translate", "-.5,0,1e-3"], (-0.5, 0.0, 0.001)), (["--translate", "1,-2,3"], (1.0, -2.0, 3.0))])
def test_an_event_takes_negative_coordinates(translate, expected):
    args = launcher.parse_arguments(["event", "--session", "s", "move", "Fixture1", *translate, "--rotate-deg",
                                     "-10,0,-25"])
    assert args.translate == expected and args.rotate_deg == (-10.0, 0.0, -25.0)


def test_a_negative_list_after_a_flag_is_refused_in_one_line(capsys):
    """A flag takes no value: the list attached to it is refused, as ``--target=-1,2,3`` would be."""
    assert launcher.main(["event", "--session", "s", "add", "Box", "--mesh", "m.stl", "--target", "-1,2,3"]) == 2
    assert "--target: ignored explicit argument '-1,2,3'" in capsys.readouterr().err


def test_features_csv_rows(cube_scenario, tmp_path, capsys):
    out = tmp_path / "features.csv"
    assert launcher.main(["features", str(cube_scenario), "--out", str(out)]) == 0
    rows = list(csv.DictReader(out.open()))
    # range [-3, 3]^2 x [-1, 1] with voxel 1: 6 x 6 x 2 centres, the 4 x 2 next to the cube are too close
    candidates = {row["candidate"] for row in rows}
    assert len(candidates) == 6 * 6 * 2 - 4 * 2 and len(rows) == len(candidates) * 12
    for row in rows:
        assert 0 <= int(row["VIS"]) <= int(row["FOV"]) <= 3 and 0 <= int(row["RES"]) <= 3
        if row["inspected"] == "1":
            assert row["VIS"] == row["DOF"] == row["RES"] == row["FOR"] == "3"


def evaluate_cube(factory, tmp_path, capsys, first, second) -> dict:
    """``vantage evaluate`` of two cameras at the given positions looking at the cube."""
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    scenario = factory.scenario(base_scenario())
    result = tmp_path / "result.json"
    failed = {"id": "cam-2", "status": "failed"}
    result.write_text(json.dumps({"agents": [
        {"id": "cam-1", "position": first, "target": "Target1"},
        failed if second is None else failed | {"position": second, "target": "Target1"}]}))
    capsys.readouterr()
    assert launcher.main(["evaluate", str(scenario), str(result)]) == 0
    return json.loads(capsys.readouterr().out)


def test_evaluate_hand_placement(factory, tmp_path, capsys):
    # one camera in front (sees face y-), one behind (sees face y+): 2 of 6 faces
    report = evaluate_cube(factory, tmp_path, capsys, [0.0, -5.0, 0.0], [0.0, 5.0, 0.0])
    assert report["coverage"]["all"] == pytest.approx(2 / 6)
    assert [a["utility"] for a in report["agents"]] == pytest.approx([60.0, 60.0])
    # nothing seen twice: the adjusted utilities equal the local ones, the global is their sum
    assert report["global_utility"] == pytest.approx(120.0)


def test_evaluate_overlap_is_subtracted(factory, tmp_path, capsys):
    report = evaluate_cube(factory, tmp_path, capsys, [0.0, -5.0, 0.0], [0.0, -4.5, 0.0])
    # both see the same 4 vertices: mu_adj = mu - 100 x 4/8
    for agent in report["agents"]:
        assert agent["adjusted_utility"] == pytest.approx(agent["utility"] - 50.0)


def test_evaluate_leaves_out_a_camera_that_failed(factory, tmp_path, capsys):
    # a run's result names a killed camera with no position: it inspects nothing
    report = evaluate_cube(factory, tmp_path, capsys, [0.0, -5.0, 0.0], None)
    assert [a["id"] for a in report["agents"]] == ["cam-1"] and report["coverage"]["all"] == pytest.approx(1 / 6)


def test_evaluate_rejects_unknown_camera(cube_scenario, tmp_path, capsys):
    result = tmp_path / "result.json"
    result.write_text(json.dumps({"agents": [{"id": "cam-9", "position": [0, -5, 0], "target": "Target1"}]}))
    assert launcher.main(["evaluate", str(cube_scenario), str(result)]) == 2
    assert "agents[0].id" in capsys.readouterr().err


def test_greedy_covers_more_with_more_cameras(factory, tmp_path, capsys):
    factory.scene({"Target1": (CUBE_VERTICES, CUBE_FACES)})
    data = base_scenario()
    data["cameras"][0]["range_of_motion"] = {"min": [-5, -5, -1], "max": [5, 5, 1]}  # far enough to focus
    cube_scenario = factory.scenario(data)
    covers = []
    for n in (1, 2, 4):
        out = tmp_path / f"greedy{n}.json"
        assert launcher.main(["greedy", str(cube_scenario), "--agents", str(n), "--out", str(out)]) == 0
        covers.append(json.loads(out.read_text())["coverage"]["all"])
    assert covers[0] < covers[1] <= covers[2]


def test_a_reader_that_goes_away_ends_the_command_quietly(tmp_path):
    from launch.recorder import write_trace

    trace = tmp_path / "trace.jsonl"
    write_trace(trace, [{"msg_id": i, "sender": "cam-1", "receiver": "*", "type": "TERM", "session": "s",
                         "round": 0, "content": {"position": [float(i), 0.0, 0.0]}} for i in range(20000)])
    command = [sys.executable, str(ROOT / "launcher.py"), "trace", str(trace)]
    reader = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    reader.stdout.readline()  # `| head -1`
    reader.stdout.close()
    stderr = reader.stderr.read()
    assert reader.wait(60) == EXIT_BROKEN_PIPE
    assert "Traceback" not in stderr, stderr
