"""Events of a living session as real processes: a scenario's ``events:`` played by ``vantage run`` (each once
the arrangement before it is at rest, then the run ends), and ``vantage event`` against ``vantage run --stay``:
the scene server makes a revision, the cameras follow it, the launcher writes each arrangement checked in
the revision it was planned for; a bad event is one line, exit 2, and the session goes on unharmed."""
from __future__ import annotations

import json

import pytest
import yaml

from sessions import revisions, vantage, wait_for
from conftest import HEAVY, ROOT
from launch.process import ChildProcess, vantage_command
from scene.camera_ids import with_camera
from scene.evaluation import Placement, evaluate
from scene.events import MoveEvent, RemoveEvent
from scene.problem import build_problem
from scene.revision import revise
from scene.scenario import load_scenario

PLANT = ROOT / "scenarios" / "plant_16.yaml"
SMALL = ROOT / "scenarios" / "multi_target_2cams.yaml"
SCENE_EVENTS = [{"kind": "move", "object": "Fixture1", "translate": [0.4, -0.3, 0.0], "rotate_deg": [0.0, 0.0, 25.0]},
                {"kind": "remove", "object": "Target4"}]


def _with_events(tmp_path, source, events) -> str:
    data = yaml.safe_load(source.read_text())
    data["scene"]["file"] = str((source.parent / data["scene"]["file"]).resolve())
    data["events"] = events
    path = tmp_path / source.name
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _coverage_in_revision(scenario_path: str, agents: list[dict], events: list) -> float:
    """The arrangement's coverage in the scene the events make, computed here from scratch."""
    scenario = load_scenario(scenario_path)
    for agent in agents:
        scenario = with_camera(scenario, agent["id"])
    problem = build_problem(scenario)
    problem.agents_tables()
    for number, event in enumerate(events, start=1):
        problem = revise(problem, event, number).problem
    placed = [Placement(a["id"], tuple(a["position"]), a["target"]) for a in agents if a["status"] == "final"]
    return evaluate(problem, placed)["coverage"]["all"]


@HEAVY
def test_a_scenarios_events_are_played_in_order_and_the_run_ends(tmp_path, router):
    events = [SCENE_EVENTS[0], {"kind": "stop", "camera": "cell2-cam-3"},
              {"kind": "add-camera", "like": "cell1-cam-1"}, SCENE_EVENTS[1]]
    scenario = _with_events(tmp_path, PLANT, events)
    done = vantage("run", scenario, "--connect", router, "--out", str(tmp_path / "out"))
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    revisions = result["revisions"]
    assert [r["scene_revision"] for r in revisions] == [0, 1, 1, 1, 2]
    assert all(r["invariants"]["ok"] and r["converged"] for r in revisions), revisions
    assert "stop camera cell2-cam-3" in revisions[2]["events"]
    assert revisions[3]["events"] == ["add camera cell1-cam-5 like cell1-cam-1"]
    statuses = {a["id"]: a["status"] for a in result["agents"]}
    assert statuses.pop("cell2-cam-3") == "stopped" and statuses.pop("cell1-cam-5") == "final"
    assert set(statuses.values()) == {"final"}
    # the launcher checked the last arrangement in the scene both events made, as one computed afresh does
    made = [MoveEvent(**SCENE_EVENTS[0]), RemoveEvent(**SCENE_EVENTS[1])]
    assert result["coverage"]["all"] == pytest.approx(_coverage_in_revision(scenario, result["agents"], made))
    assert "Target4" not in result["coverage"]
    # vantage trace marks each arrangement where it came, the events before the messages they caused
    table = vantage("trace", str(tmp_path / "out" / "trace.jsonl")).stdout.splitlines()
    marks = [row for row in table if row.startswith("-----")]
    assert [row.split(":")[0] for row in marks if "arrangement" in row] == [
        f"----- arrangement {k} (scene revision {r['scene_revision']})" for k, r in enumerate(revisions, start=1)]
    assert marks.index(next(m for m in marks if "stop camera cell2-cam-3" in m)) == marks.index(
        next(m for m in marks if m.startswith("----- arrangement 2"))) + 1
    messages = [row for row in table[1:] if not row.startswith("-----")]
    assert len(messages) <= result["messages"]["total"] and messages  # repeats are left out, as ever


def test_vantage_event_changes_a_running_session_and_a_bad_one_harms_nothing(tmp_path, router):
    out, stderr, session = tmp_path / "out", tmp_path / "stderr", "events-test"
    launcher = ChildProcess(vantage_command("run", str(SMALL), "--stay", "--connect", router, "--session", session,
                                            "--mode", "coverage", "--out", str(out)), "run", stderr=stderr.open("w"))
    bus = ("--session", session, "--connect", router)
    try:
        wait_for(lambda: "the session stays" in stderr.read_text(), "staying line", 120)
        for bad, field in ((("move", "Shelf"), "no object 'Shelf'"), (("stop", "cam-9"), "no live camera 'cam-9'"),
                           (("add-camera", "--like", "cam-9"), "no camera 'cam-9'"),
                           (("add", "Box", "--mesh", str(tmp_path / "none.stl")), "no such file"),
                           (("move", "Stool", "--translate", "1,2"), "X,Y,Z"),
                           (("weight", "Target9", "2"), "no target 'Target9'"), (("weight", "Target1", "-1"), "not a weight")):
            refused = vantage("event", *bus, *bad)
            assert refused.returncode == 2, (bad, refused.stderr)
            assert field in refused.stderr and refused.stderr.count("\n") == 1 and "Traceback" not in refused.stderr
        assert len(revisions(out)) == 1  # nothing changed
        moved = vantage("event", *bus, "move", "Stool", "--translate", "0.3,0,0", "--rotate-deg", "0,0,30")
        assert moved.returncode == 0 and moved.stdout.startswith("revision 1: move Stool"), moved.stderr
        latest = wait_for(lambda: (r := revisions(out)) and len(r) >= 2 and r[-1], "second arrangement", 60)
        assert latest["scene_revision"] == 1 and latest["invariants"]["ok"], latest
        poses = json.loads(vantage("registry", *bus, "--json").stdout)
        assert {record["pose"]["revision"] for record in poses} == {1}
        weighed = vantage("event", *bus, "weight", "Target2", "0")  # both then look at what counts
        assert weighed.returncode == 0 and weighed.stdout.startswith("revision 2: weigh target Target2"), weighed.stderr
        latest = wait_for(lambda: (r := revisions(out)) and r[-1]["scene_revision"] == 2 and r[-1], "weighed", 60)
        assert latest["invariants"]["ok"] and latest["weights"] == {"Target1": 1.0, "Target2": 0.0}, latest
        assert {a["target"] for a in latest["agents"]} == {"Target1"}
        added = vantage("event", *bus, "add-camera", "--like", "cam-1")
        assert added.returncode == 0 and "cam-3" in added.stdout, added.stderr
        latest = wait_for(lambda: (r := revisions(out)) and any(a["id"] == "cam-3" and a["status"] == "final"
                                                                  for a in r[-1]["agents"]) and r[-1], "camera added", 90)
        assert latest["invariants"]["ok"], latest
        stopped = vantage("event", *bus, "stop", "cam-2")
        assert stopped.returncode == 0, stopped.stderr
        latest = wait_for(lambda: (r := revisions(out)) and any(a["id"] == "cam-2" and a["status"] == "stopped"
                                                                  for a in r[-1]["agents"]) and r[-1], "camera stopped", 60)
        assert latest["invariants"]["ok"], latest
        assert vantage("stop", *bus).returncode == 0
        assert launcher.popen.wait(60) == 0, stderr.read_text()
    finally:
        launcher.stop()
