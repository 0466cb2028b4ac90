"""Object search end to end: every bundled search scenario as real processes over Zenoh gives what the
in-process simulation of the same searchers gives; bad search blocks end with exit 2 and one line."""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

import launcher
from launch.run import run
from conftest import ROOT, bundled
from scene.scenario import load_scenario, scenario_files
from search.team import simulate
from search.world import SearchWorld, load_triangles

SEARCHES = scenario_files(ROOT / "scenarios", task="search")


def test_there_are_bundled_searches():
    assert {p.stem for p in SEARCHES} >= {"search_sim1", "search_sim2_sigma0_5", "search_sim2_sigma1_5",
                                          "search_sim2_sigma5_0", "search_office"}


@pytest.mark.parametrize("path", SEARCHES, ids=[p.stem for p in SEARCHES])
def test_bundled_search_runs_as_processes_like_the_simulation(path, tmp_path, shared_bus):
    assert run(str(path), out=str(tmp_path), connect=shared_bus) == 0
    result = json.loads((tmp_path / "result.json").read_text())
    scenario = load_scenario(path)
    spec = scenario.spec.search
    expected = simulate(spec, SearchWorld(spec, load_triangles(scenario), scenario.seed), len(scenario.cameras),
                        scenario.seed)
    ids = [camera.id for camera in scenario.cameras]
    assert result["found"] == expected.found
    assert result["found_by"] == (ids[expected.finder] if expected.found else None)
    assert result["time_s"] == expected.time_s
    assert (result["actions"], result["looks"], result["moves"]) == (expected.actions, expected.looks, expected.moves)
    assert np.allclose(result["detection_curve"], expected.curve, atol=1e-12)
    assert all(agent["status"] == "final" for agent in result["agents"])
    trace = [json.loads(line) for line in (tmp_path / "trace.jsonl").read_text().splitlines()]
    assert {m["type"] for m in trace} <= {"LOOK", "MOVE", "RESULT", "TERM", "PING", "ACK"}
    assert "target_true" not in (tmp_path / "trace.jsonl").read_text()


def long_search(tmp_path, **extra) -> str:
    """Two searchers that rarely detect anything (low peak): many looks before the budget ends."""
    data = bundled("search_sim2_sigma5_0")
    data["cameras"][0]["count"] = 2
    data["search"]["detection"]["peak"] = 0.02
    data["search"]["move_threshold"] = 0.0
    data["search"]["budget_s"] = 60.0
    path = tmp_path / "two.yaml"
    path.write_text(yaml.safe_dump({**data, **extra}))
    return str(path)


def test_two_searchers_share_their_failures(tmp_path):
    """With two searchers the team looks at different places at once: no look repeats another's."""
    path = long_search(tmp_path)
    assert run(str(path), out=str(tmp_path / "out")) == 0
    trace = [json.loads(line) for line in (tmp_path / "out" / "trace.jsonl").read_text().splitlines()]
    looks = [(m["content"]["pan"], m["content"]["tilt"], m["content"]["zoom"]) for m in trace if m["type"] == "LOOK"]
    senders = {m["sender"] for m in trace if m["type"] == "LOOK"}
    assert senders == {"searcher-1", "searcher-2"} and len(looks) > 4
    assert len(set(looks)) == len(looks)  # same start, same table: only shared failures keep them apart


def test_a_killed_searcher_leaves_the_others_searching(tmp_path):
    path = long_search(tmp_path, faults=[{"kind": "kill", "agent": "searcher-2", "round": 3}])
    assert run(str(path), out=str(tmp_path / "out")) == 0
    result = json.loads((tmp_path / "out" / "result.json").read_text())
    agents = {agent["id"]: agent for agent in result["agents"]}
    assert agents["searcher-2"]["status"] == "failed"
    assert agents["searcher-1"]["status"] == "final" and agents["searcher-1"]["reason"] in ("budget", "found")
    trace = [json.loads(line) for line in (tmp_path / "out" / "trace.jsonl").read_text().splitlines()]
    looks = [m for m in trace if m["type"] == "LOOK"]
    assert sum(m["sender"] == "searcher-2" for m in looks) <= 5
    assert sum(m["sender"] == "searcher-1" for m in looks) > 10  # it went on alone


def test_lost_repeated_and_late_messages_change_nothing_in_a_search(tmp_path):
    """The lossy run against the simulation of the same search (which the clean processes equal:
    test_bundled_search_runs_as_processes_like_the_simulation): a LOOK and a RESULT a look, a MOVE a
    move, a TERM a searcher."""
    data = bundled("search_office")
    data["search"]["target_true"] = [0.6, 0.6, 0.3]  # a corner far from both: some 90 looks and 5 moves
    faults = [{"kind": "drop", "p": 0.05}, {"kind": "duplicate", "p": 0.05}, {"kind": "delay", "ms": [0, 50]}]
    path = tmp_path / "faulty.yaml"
    path.write_text(yaml.safe_dump({**data, "faults": faults}))
    assert run(str(path), out=str(tmp_path / "faulty")) == 0
    result = json.loads((tmp_path / "faulty" / "result.json").read_text())
    scenario = load_scenario(path)
    spec = scenario.spec.search
    clean = simulate(spec, SearchWorld(spec, load_triangles(scenario), scenario.seed), len(scenario.cameras),
                     scenario.seed)
    ids = [camera.id for camera in scenario.cameras]
    # PINGs and their ACKs pull what was lost: a lossy run has more of them, and the rest is the same
    searched = {kind: n for kind, n in result["messages"]["by_type"].items() if kind not in ("PING", "ACK")}
    expected = {"LOOK": clean.looks, "MOVE": clean.moves, "RESULT": clean.looks, "TERM": len(ids)}
    assert searched == {kind: n for kind, n in expected.items() if n}
    assert (result["found_by"], result["time_s"], result["actions"], result["looks"], result["moves"]) == \
        (ids[clean.finder], clean.time_s, clean.actions, clean.looks, clean.moves)
    assert np.allclose(result["detection_curve"], clean.curve, atol=1e-12)
    assert clean.found and clean.looks > 20


BAD = [
    ("far0 <= near0", "search.detection.far0", 1.0, "search.detection", "greater than near0"),
    ("target outside", "search.target_true", [9.0, 1.0, 1.0], "search", "outside the region"),
    ("unknown prior", "search.prior", {"kind": "psychic"}, "search.prior", "psychic"),
    ("no search block", "search", None, "search", "needs a search block"),
    ("negative cube", "search.cube", -0.1, "search.cube", "greater than 0"),
    ("start outside", "search.starts", [[7.0, 1.0]], "search", "outside the region"),
]


@pytest.mark.parametrize("name,key,value,field,words", BAD, ids=[b[0] for b in BAD])
def test_bad_search_blocks(tmp_path, capsys, name, key, value, field, words):
    data = bundled("search_sim1")
    node = data
    *parents, last = key.split(".")
    for part in parents:
        node = node[part]
    if value is None:
        del node[last]
    else:
        node[last] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    code = launcher.main(["run", str(path), "--out", str(tmp_path / "out")])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert str(path) in lines[0] and f": {field}" in lines[0] and words in lines[0], lines[0]
    assert not (tmp_path / "out" / "result.json").exists()


def test_search_recording_shows_belief_views_paths_and_spheres(tmp_path):
    from test_viewer import rows_by_column

    assert run(str(ROOT / "scenarios" / "search_sim1.yaml"), out=str(tmp_path), rerun="save") == 0
    result = json.loads((tmp_path / "result.json").read_text())
    counts, values = rows_by_column(tmp_path / "search.rrd")
    rows = {entity: n for (entity, column), n in counts.items() if column.endswith(("Position3D", "LineStrip3D", "Scalar"))
            or ":positions" in column or ":strips" in column or ":scalars" in column}
    base = "/world/searchers/searcher-1"
    assert rows[f"{base}/view"] == result["looks"]
    assert rows[f"{base}/path"] == rows[f"{base}/sensed"] == result["moves"] + 1
    assert rows["/world/belief"] == result["looks"] + 1
    assert rows["/search/detection"] == result["looks"]
    curve = [v for (entity, column), vs in values.items() if entity == "/search/detection" for v in vs]
    assert np.allclose(np.ravel(curve), result["detection_curve"])
    assert any(entity.startswith("/world/room/Obstacle") for entity, _ in counts)


def test_a_look_naming_cubes_the_search_does_not_have_is_dropped_and_counted():
    from agents.search_agent import SearchAgent
    from protocol.messages import LOOK, Envelope

    scenario = load_scenario(ROOT / "scenarios" / "search_office.yaml")
    agent = SearchAgent(scenario, scenario.cameras[0], "s", "tcp/127.0.0.1:1")
    bogus = LOOK(seq=0, position=(1.0, 1.0, 1.5), pan=0.0, tilt=1.0, zoom=0, start_s=0.0, end_s=2.0,
                 probability=0.1, cubes=[10**9], b=[0.5])
    agent.on_message(Envelope(msg_id=0, sender="searcher-2", receiver="*", session="s", round=0, content=bogus))
    assert agent.invalid == 1 and not agent.announced


def test_a_peer_that_ended_is_waited_for_until_all_it_announced_arrived():
    """Copies are delayed apart: a TERM may overtake the peer's last LOOK. Acting then would be acting
    without that look; the TERM's round says how many actions the peer announced in all."""
    from agents.search_agent import SearchAgent
    from protocol.messages import LOOK, TERM, Envelope

    scenario = load_scenario(ROOT / "scenarios" / "search_office.yaml")
    agent = SearchAgent(scenario, scenario.cameras[0], "s", "tcp/127.0.0.1:1")
    agent.peers, agent.phase = {"searcher-2"}, "searching"

    def envelope(msg_id: int, round_: int, content) -> Envelope:
        return Envelope(msg_id=msg_id, sender="searcher-2", receiver="*", session="s", round=round_, content=content)

    agent.on_message(envelope(5, 1, TERM(position=(1.0, 1.0, 1.5))))  # it announced seq 0 only
    assert agent._blockers() == {"searcher-2"}
    look = LOOK(seq=0, position=(1.0, 1.0, 1.5), pan=0.0, tilt=1.0, zoom=0, start_s=0.0, end_s=10**6,
                probability=0.1, cubes=[0], b=[0.5])
    agent.on_message(envelope(3, 0, look))
    assert agent._blockers() == set()  # all it announced is in, and its look ends after my clock
