"""The rerun recording of a negotiation, read back with rerun's own API (no GUI): entity paths and row
counts match the run; ``vantage replay`` rebuilds the same recording from the trace; a viewer failure is
only a warning."""
from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest
from rerun.chunk import RrdReader

import launcher
from launch.run import run
from conftest import ROOT
from scene.model import load_scene
from scene.scenario import load_scenario

SCENARIO = ROOT / "scenarios" / "multi_target_3cams.yaml"


def rows_by_column(path) -> tuple[Counter, dict]:
    """(entity, component column) -> non-null rows; and each column's non-null rows (lists of instances)."""
    counts, values = Counter(), {}
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" not in name:  # row ids and timelines
                continue
            column = [v for v in batch.column(name).to_pylist() if v is not None]
            counts[chunk.entity_path, name] += len(column)
            values.setdefault((chunk.entity_path, name), []).extend(column)
    return counts, values


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    out = tmp_path_factory.mktemp("viewer")
    assert run(str(SCENARIO), out=str(out), seed=5, rerun="save") == 0
    return out


def test_saved_recording_matches_the_run(saved):
    result = json.loads((saved / "result.json").read_text())
    trace = (saved / "trace.jsonl").read_text().splitlines()
    counts, values = rows_by_column(saved / "negotiation.rrd")
    rounds = result["rounds"] + 1  # rounds 0 .. result["rounds"]
    for agent in result["agents"]:
        path = f"/world/agents/{agent['id']}"
        assert counts[path, "Transform3D:translation"] == rounds  # one frustum pose per agent per round
        assert counts[path, "Pinhole:image_from_camera"] == 1
        assert counts[f"{path}/view", "Image:buffer"] == 1  # one view per final camera
        assert counts[f"/utility/{agent['id']}", "Scalars:scalars"] == rounds
        # the last pose is the final position
        assert np.allclose(values[path, "Transform3D:translation"][-1], agent["position"])
    assert counts["/messages", "TextLog:text"] == len(trace)  # one text row per message
    texts = values["/messages", "TextLog:text"]
    assert [t[0].split()[:2] for t in texts] == [[m["type"], m["sender"]] for m in map(json.loads, trace)]
    assert counts["/utility/global", "Scalars:scalars"] == rounds
    assert counts["/world/conflicts", "LineStrips3D:strips"] <= rounds
    scene = load_scene(load_scenario(SCENARIO))
    for obj in scene.objects:
        kind = "targets" if obj.is_target else "occluders"
        assert counts[f"/world/scene/{kind}/{obj.name}", "Mesh3D:vertex_positions"] == (2 if obj.is_target else 1)
    assert counts["/world/candidates/entry-0", "Points3D:positions"] > 0


def test_replay_rebuilds_the_same_recording(saved, tmp_path, capsys):
    rrd, png = tmp_path / "replay.rrd", tmp_path / "views.png"
    assert launcher.main(["replay", str(saved / "trace.jsonl"), "--rrd", str(rrd), "--png", str(png)]) == 0
    original_counts, original = rows_by_column(saved / "negotiation.rrd")
    replay_counts, replayed = rows_by_column(rrd)
    assert replay_counts == original_counts
    for column in ("Transform3D:translation", "TextLog:text", "Scalars:scalars"):
        keys = [key for key in original if key[1] == column]
        assert keys and all(original[key] == replayed[key] for key in keys)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_final_view_images_show_the_scene(saved):
    _, values = rows_by_column(saved / "negotiation.rrd")
    formats = [rows[0][0] for key, rows in values.items() if key[1] == "Image:format"]
    assert len(formats) == 3 and all(f["width"] >= 320 and f["height"] >= 240 for f in formats)
    for key, rows in values.items():
        if key[1] == "Image:buffer":
            image = np.asarray(rows[0][0], dtype=np.uint8)
            assert len(image) == 320 * 240 * 3
            assert len(np.unique(image)) > 10  # shaded geometry, not an empty frame


def test_replay_without_a_scenario_is_one_clear_line(saved, tmp_path, capsys):
    trace = tmp_path / "trace.jsonl"
    trace.write_text((saved / "trace.jsonl").read_text())
    assert launcher.main(["replay", str(trace), "--rrd", str(tmp_path / "x.rrd")]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--scenario" in error[0] and str(trace) in error[0]
    assert not (tmp_path / "x.rrd").exists()


def test_a_viewer_failure_is_a_warning(tmp_path, capsys, monkeypatch):
    import rerun as rr

    def failing_save(stream, path):  # the one stand-in of this test: a disk that refuses the recording
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rr.RecordingStream, "save", failing_save)
    assert run(str(ROOT / "scenarios" / "cube_two_cameras.yaml"), out=str(tmp_path), rerun="save") == 0
    assert "warning: rerun viewer disabled" in capsys.readouterr().err
    assert json.loads((tmp_path / "result.json").read_text())["converged"]
    assert not list(tmp_path.glob(".negotiation.rrd*"))


def test_live_view_logs_what_the_saved_recording_holds(saved, tmp_path, monkeypatch):
    """The live path, with the spawned viewer replaced by a file sink (the one stand-in of this test)."""
    import rerun as rr

    from launch.recorder import read_trace
    from scene.problem import build_problem
    from viewer.recording import LiveView

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(rr.RecordingStream, "spawn", lambda stream: stream.save(tmp_path / "live.rrd"))
    messages = read_trace(saved / "trace.jsonl")
    view = LiveView(build_problem(load_scenario(SCENARIO, seed=5)), "live")
    for end in range(0, len(messages) + 1, 7):  # the recorder's list grows while the run goes on
        view.feed(messages[:end])
    view.feed(messages)
    view.finish()
    assert rows_by_column(tmp_path / "live.rrd")[0] == rows_by_column(saved / "negotiation.rrd")[0]


def test_live_view_shows_a_living_sessions_events_and_the_revised_scene(saved, tmp_path, monkeypatch):
    """A new arrangement of a living session: its events on the timeline, the moved object where it is now."""
    import rerun as rr

    from launch.recorder import read_trace
    from scene.events import MoveEvent
    from scene.problem import build_problem
    from scene.revision import revise
    from viewer.recording import LiveView

    monkeypatch.setenv("DISPLAY", ":99")
    monkeypatch.setattr(rr.RecordingStream, "spawn", lambda stream: stream.save(tmp_path / "live.rrd"))
    problem = build_problem(load_scenario(SCENARIO, seed=5))
    view = LiveView(problem, "live")
    view.feed(read_trace(saved / "trace.jsonl"))
    moved = revise(problem, MoveEvent(kind="move", object="Stool", translate=(0.5, 0.0, 0.0)), 1).problem
    view.revised(moved, ["scene revision 1: move Stool by [0.5, 0.0, 0.0] m"])
    view.finish()
    _, values = rows_by_column(tmp_path / "live.rrd")
    texts = [text for (entity, column), rows in values.items() if entity == "/messages" and column.endswith(":text")
             for row in rows for text in row]
    assert "scene revision 1: move Stool by [0.5, 0.0, 0.0] m" in texts
    stool = [rows for (entity, column), rows in values.items()
             if entity == "/world/scene/occluders/Stool" and "vertex_positions" in column][-1][-1]
    after = next(o for o in moved.scene.objects if o.name == "Stool").mesh.vertices
    np.testing.assert_allclose(np.asarray(stool, dtype=float).reshape(-1, 3), after, atol=1e-5)


def test_spawn_without_a_display_is_a_warning(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert run(str(ROOT / "scenarios" / "cube_two_cameras.yaml"), out=str(tmp_path), rerun="spawn") == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and "no display" in warnings[0]


def _blueprint_views(path) -> dict[str, tuple[str, str]]:
    """display name -> (view class, origin) of the views of a recording's blueprint."""
    reader = RrdReader(path)
    views = {}
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            batch = chunk.to_record_batch()
            columns = {name.split(":")[-1]: batch.column(name).to_pylist() for name in batch.schema.names
                       if name.split(":")[-1] in ("class_identifier", "display_name", "space_origin")}
            if "class_identifier" in columns:
                views[columns["display_name"][0][0]] = (columns["class_identifier"][0][0], columns["space_origin"][0][0])
    return views


def test_the_recording_carries_a_layout_with_one_world_view_and_a_tab_per_camera(saved):
    """rerun's automatic layout gave each camera panels of its own; the blueprint sent with the recording
    has the 3D world, the cameras' utilities in one plot, coverage and global utility in another, the
    messages, and one 2D tab per camera on its view."""
    result = json.loads((saved / "result.json").read_text())
    views = _blueprint_views(saved / "negotiation.rrd")
    assert views["World"] == ("3D", "world")
    assert views["Utility of each camera"] == ("TimeSeries", "utility")
    assert views["Coverage and global utility"][0] == "TimeSeries"
    assert views["Messages"] == ("TextLog", "messages")
    cameras = {a["id"] for a in result["agents"]}
    assert {name for name, (kind, _) in views.items() if kind == "2D"} == cameras
    assert len(views) == 4 + len(cameras)


def test_a_living_sessions_arrangements_and_events_are_on_the_saved_timeline(saved, tmp_path):
    """``--rerun save`` (and ``vantage replay``) of a living session: each arrangement of result.json's
    ``revisions`` is a line after the messages that made it, the events after it, before the next ones."""
    from launch.recorder import read_trace
    from protocol.trace import ordered
    from scene.problem import build_problem
    from viewer.recording import save_recording

    messages = read_trace(saved / "trace.jsonl")
    half = len(messages) // 2
    revision = {"converged": True, "invariants": {"ok": True, "violations": []}, "coverage": 0.5}
    revisions = [{**revision, "revision": 1, "scene_revision": 0, "events": [], "messages": half},
                 {**revision, "revision": 2, "scene_revision": 1, "events": ["move Box by [0.1, 0.0, 0.0] m"],
                  "messages": len(messages)}]
    problem = build_problem(load_scenario(SCENARIO, seed=5))
    save_recording(problem, messages, tmp_path / "living.rrd", "living", revisions)
    texts = [t[0] for t in rows_by_column(tmp_path / "living.rrd")[1]["/messages", "TextLog:text"]]
    marks = [k for k, text in enumerate(texts) if text.startswith("-----")]
    assert marks == [half, half + 1, len(texts) - 1] and len(texts) == len(messages) + 3
    assert texts[half + 1] == "----- event: move Box by [0.1, 0.0, 0.0] m"
    assert [t.split()[:2] for k, t in enumerate(texts) if k not in marks] == [
        [m["type"], m["sender"]] for m in ordered(messages)]
