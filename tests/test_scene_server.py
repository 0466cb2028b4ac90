"""The scene server in its own process answers what the in-process engine computes, and errors come
back as typed replies, not timeouts."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest
import zenoh

from launch.process import ChildProcess, vantage_command
from conftest import ROOT
from protocol.transport import client_config
from scene.client import SceneClient, SceneError
from scene.problem import build_problem
from scene.scenario import load_scenario

SCENARIO = ROOT / "scenarios" / "dxf_cell.yaml"


@pytest.fixture(scope="module")
def local_problem():
    problem = build_problem(load_scenario(SCENARIO))
    problem.features(0)
    return problem


@pytest.fixture(scope="module")
def scene_client(shared_bus):
    """One server for the module's questions (none changes it): a server started for each took 3-4 s."""
    server = ChildProcess(vantage_command("scene-server", str(SCENARIO), "--connect", shared_bus, "--session",
                                          "scene-server-test"), "scene-server")
    try:
        server.wait_ready(120)
        with zenoh.open(client_config(shared_bus)) as session:
            yield SceneClient(session, "scene-server-test", timeout_s=20)
    finally:
        server.stop()


def test_answers_equal_the_engine(scene_client, local_problem):
    targets = scene_client.targets()
    assert targets.names == local_problem.scene.targets.names
    np.testing.assert_array_equal(targets.faces, local_problem.scene.targets.faces)
    candidates = scene_client.candidates(0)
    np.testing.assert_array_equal(candidates, local_problem.models[0].candidates)
    table = scene_client.features(0, len(candidates))
    local = local_problem.features(0)
    for name in ("visible", "in_view", "in_focus", "resolved", "oriented", "inspected", "counts"):
        np.testing.assert_array_equal(getattr(table, name), getattr(local, name), err_msg=name)


def test_an_agent_gets_only_the_arrays_it_holds(scene_client, local_problem):
    local = local_problem.features(0)
    arrays = scene_client.feature_arrays(0, local.n_candidates, ("inspected", "counts"))
    assert set(arrays) == {"positions", "inspected", "counts"}
    for name, values in arrays.items():
        np.testing.assert_array_equal(values, getattr(local, name), err_msg=name)


def test_a_coverage_agent_gets_the_inspected_facets_over_the_bus(scene_client, local_problem):
    rows = local_problem.inspected_rows(0)
    assert rows.packs_smaller  # dxf_cell's actions inspect 27% of its facets
    packed = scene_client.inspected(0, len(rows.positions), rows.n_targets)
    np.testing.assert_array_equal(packed, rows.packed().reshape(rows.n_actions, -1))


@pytest.mark.parametrize("name", ["dxf_cell", "plant_16"])
def test_inspected_facets_come_in_the_smaller_layout_batch_by_batch(name, monkeypatch):
    """The scene server's layout for an entry (packed at 27% of facets, rows at 2.5%), the same for every
    batch, and what the agent builds of it equals what the simulator builds in process."""
    from agents.knowledge import KnowledgeBase
    from scene.queries import answer
    from scene.server import SceneService

    problem = build_problem(load_scenario(ROOT / "scenarios" / f"{name}.yaml", mode="coverage"))
    service = SceneService(problem)
    client = SceneClient(None, "in-process")
    monkeypatch.setattr(client, "ask", lambda query, request=None: answer(service, query, json.dumps(request).encode())[1])
    monkeypatch.setattr("scene.client.BATCH", 7)  # uneven batches
    rows = problem.inspected_rows(0)
    layout = client.inspected(0, len(rows.positions), rows.n_targets)
    assert isinstance(layout, np.ndarray) == rows.packs_smaller == (name == "dxf_cell")
    fetched, built = KnowledgeBase.fetch(client, problem.scene.targets, 0, problem.scenario.utility), KnowledgeBase.of_entry(problem, 0)
    assert type(fetched.inspected) is type(built.inspected)
    np.testing.assert_array_equal(fetched.candidates, built.candidates)
    every = np.arange(rows.n_actions)
    np.testing.assert_array_equal(fetched.frame, built.frame)
    np.testing.assert_array_equal(fetched.inspected.rows(every), built.inspected.rows(every))
    whole = np.unpackbits(rows.packed().reshape(rows.n_actions, -1), axis=1, count=rows.n_faces).astype(bool)
    np.testing.assert_array_equal(fetched.inspected.rows(every), whole[:, fetched.frame])
    assert whole.sum() == fetched.inspected.rows(every).sum()  # no facet outside the frame


def test_collision_and_focus(scene_client, local_problem):
    inside = local_problem.scene.targets.centroids[0].tolist()
    assert scene_client.feasible([inside, [0.0, 0.0, 2.0]], 0.05) == [False, True]
    optics = local_problem.models[0].optics
    answer = json.loads(scene_client.ask("focus", {"camera": [0, -3, 0.15], "look_at": [0, 0, 0.15],
                                                    "points": [[0, 0, 0.15], [0, -2.9, 0.15]]}))
    assert answer["near"] == pytest.approx(optics.near) and answer["depth"] == pytest.approx([3.0, 0.1])
    assert answer["in_focus"] == [True, False]


@pytest.mark.parametrize("name,request_body,kind", [
    ("features", {"entry": 7, "candidates": [0]}, "bad_request"),
    ("features", {"entry": 0, "candidates": [10**9]}, "bad_request"),
    ("features", {"entry": 0}, "bad_request"),
    ("features", {"entry": 0, "candidates": [0], "fields": ["mesh"]}, "bad_request"),
    ("inspected", {"entry": 0, "candidates": [-1]}, "bad_request"),
    ("inspected", {"entry": 3, "candidates": [0]}, "bad_request"),
    ("collision", {"positions": "nowhere"}, "bad_request"),
    ("focus", {"camera": [0, 0, 0], "look_at": [0, 0, 0], "points": []}, "bad_request"),
])
def test_errors_are_typed_replies(scene_client, name, request_body, kind):
    started = time.monotonic()
    with pytest.raises(SceneError) as error:
        scene_client.ask(name, request_body)
    assert error.value.kind == kind
    assert time.monotonic() - started < 5.0  # an answer, not a timeout


class _Failing:
    QUERIES = ("features",)

    def features(self, payload: bytes) -> bytes:
        return np.zeros(2)[payload[0]]  # an IndexError of the server's own, for any payload


def test_an_internal_error_is_logged_with_its_stack_and_the_reply_says_where(caplog):
    from scene.queries import answer

    ok, reply = answer(_Failing(), "features", b"\x07")
    assert not ok
    error = json.loads(reply)
    assert error["error"] == "internal" and error["message"].startswith("IndexError: ")
    assert "traceback is in the server's log" in error["message"]
    (record,) = [r for r in caplog.records if r.name == "scene.queries"]
    assert record.exc_info is not None and "features" in record.getMessage()


def test_the_reply_names_the_log_file_the_server_writes(tmp_path):
    import subprocess
    import sys

    log = tmp_path / "scene-server.log"
    with log.open("w") as stderr:
        done = subprocess.run([sys.executable, "-c", "from scene.queries import where_i_log; print(where_i_log())"],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=stderr, text=True, timeout=60)
    assert done.stdout.strip() == str(log)
