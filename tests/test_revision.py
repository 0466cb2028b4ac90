"""Scene revisions (scene/revision.py): an event's rows, computed only where they can change, are bit for bit
those of the revised scene computed from scratch; the entries said to have changed are those that did."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from agents.knowledge import KnowledgeBase
from launch.revision_follower import known_rows
from scene.candidates import CollisionWorld, candidate_positions
from scene.errors import InputError
from scene.events import AddEvent, MoveEvent, RemoveEvent
from scene.problem import Problem, build_problem
from scene.revision import Revision, _sight_lines_cross, revise
from scene.scenario import load_scenario
from scene.event_feed import RevisionNotice, RevisionWatch, rows_attachment

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scenarios"))
from generate import write_plant  # noqa: E402

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.fixture(scope="module")
def plant() -> Problem:
    problem = build_problem(load_scenario(SCENARIOS / "plant_16.yaml"))
    problem.agents_tables()
    return problem


def from_scratch(revised: Problem) -> Problem:
    """The revised scene planned afresh: every entry's candidates and rows computed whole."""
    scenario, scene = revised.scenario, revised.scene
    fresh = Problem(scenario, scene, CollisionWorld.from_scene(scene), {}, {}, frame=revised.frame)
    for camera in scenario.cameras:
        model = revised.models[camera.entry]
        positions = candidate_positions(scene, fresh.collisions, camera.range_of_motion, camera.voxel_size,
                                        camera.body_radius)
        fresh.models[camera.entry] = type(model)(model.entry, model.optics, model.body_radius, model.weight, positions)
    return fresh


class _NoBus:
    def declare_subscriber(self, key, callback, history=False):
        return None

    def liveliness(self):
        return self


def assert_same_tables(revision: Revision, before: Problem) -> None:
    """The revised rows are a fresh computation's, the entries said changed are those that did, and a table
    whose changed candidates the revision lists is the revised one once those candidates' rows (and only
    theirs: each changed) are replaced by those the revision's notice brings (scene/event_feed.py), as a
    camera holding it does (agents/camera_agent.py)."""
    revised, changed = revision.problem, revision.changed
    fresh = from_scratch(revised)
    for entry in before.models:
        ours, theirs = revised.inspected_rows(entry), fresh.inspected_rows(entry)
        np.testing.assert_array_equal(ours.positions, theirs.positions)
        np.testing.assert_array_equal(ours.offsets, theirs.offsets)
        np.testing.assert_array_equal(ours.facets, theirs.facets)
        old = before.inspected_rows(entry)
        same = (old.n_targets == ours.n_targets and np.array_equal(old.offsets, ours.offsets)
                and np.array_equal(old.facets, ours.facets) and np.array_equal(old.positions, ours.positions))
        assert (entry not in changed) == same, entry
    assert set(revision.changed_candidates) <= changed
    notice = RevisionNotice(revision=1, changed_entries=sorted(changed),
                            changed_candidates={e: c.tolist() for e, c in revision.changed_candidates.items()})
    watch = RevisionWatch(_NoBus(), "s")  # the notice and its attachment as a camera's subscriber takes them
    watch.take(notice.model_dump_json().encode(), rows_attachment(revised, notice))
    for entry, candidates in revision.changed_candidates.items():
        held = KnowledgeBase.from_rows(before.scene.targets, before.inspected_rows(entry))
        patched = held.with_rows(candidates.tolist(), watch.changed_rows(1, entry))
        whole = KnowledgeBase.of_entry(revised, entry)
        assert type(patched.inspected) is type(whole.inspected)
        assert all(np.array_equal(patched.facets_of(a), whole.facets_of(a)) for a in range(whole.n_actions))
        n_targets = len(whole.targets.names)
        assert all(any(not np.array_equal(held.facets_of(c * n_targets + t), whole.facets_of(c * n_targets + t))
                       for t in range(n_targets)) for c in candidates)


@pytest.mark.parametrize("event", [
    MoveEvent(kind="move", object="Fixture1", translate=(0.4, -0.3, 0.0), rotate_deg=(0.0, 0.0, 25.0)),
    MoveEvent(kind="move", object="Target2", translate=(0.2, 0.1, 0.0)),
    RemoveEvent(kind="remove", object="Column3"),
    RemoveEvent(kind="remove", object="Target4"),
], ids=["fixture moved", "target moved", "column removed", "target removed"])
def test_revised_rows_are_those_of_a_fresh_computation(plant, event):
    revision = revise(plant, event, 1)
    assert_same_tables(revision, plant)
    if event.object.startswith("Fixture"):
        assert revision.changed and not revision.targets_changed
    if event.object.startswith("Target"):
        assert revision.targets_changed


def test_a_fixture_moved_changes_the_tables_of_its_cell_and_those_beside_it(tmp_path):
    """A 64-camera plant of 16 cells: a moved fixture's rows are computed again for the candidates that reach
    it only, and the entries of far cells are not said to change."""
    (tmp_path / "scenes").mkdir()
    name = write_plant(tmp_path, tmp_path / "scenes", 4, 4)
    problem = build_problem(load_scenario(tmp_path / f"{name}.yaml"))
    problem.agents_tables()
    revision = revise(problem, MoveEvent(kind="move", object="Fixture6", translate=(0.3, -0.2, 0.0),
                                         rotate_deg=(0.0, 0.0, 20.0)), 1)
    assert_same_tables(revision, problem)
    assert 0 < len(revision.changed) <= len(problem.models) / 2
    assert revision.recomputed <= sum(len(m.candidates) for m in problem.models.values()) / 3


@pytest.mark.parametrize("event", [
    MoveEvent(kind="move", object="Fixture1", translate=(0.4, -0.3, 0.0), rotate_deg=(0.0, 0.0, 25.0)),
    RemoveEvent(kind="remove", object="Column3"),
    MoveEvent(kind="move", object="Target2", translate=(0.2, 0.1, 0.0)),
], ids=["fixture moved", "column removed", "target moved"])
def test_the_launchers_revision_from_the_notices_rows_is_the_scene_servers(plant, event):
    """The launcher makes each revision again from its notice (launch/revision_follower.py): the rows it
    brings taken, no ray cast for them, and every entry's rows those of the scene server's revision."""
    served = revise(plant, event, 1)
    notice = RevisionNotice(revision=1, changed_entries=sorted(served.changed), targets_changed=served.targets_changed,
                            changed_candidates={e: c.tolist() for e, c in served.changed_candidates.items()})
    watch = RevisionWatch(_NoBus(), "s")
    watch.take(notice.model_dump_json().encode(), rows_attachment(served.problem, notice))
    known = known_rows(notice, watch)
    assert (known is None) == served.targets_changed
    again = revise(plant, event, 1, known=known)
    for entry in plant.models:
        ours, theirs = again.problem.inspected_rows(entry), served.problem.inspected_rows(entry)
        np.testing.assert_array_equal(ours.positions, theirs.positions)
        np.testing.assert_array_equal(ours.offsets, theirs.offsets)
        np.testing.assert_array_equal(ours.facets, theirs.facets)
    assert again.changed == served.changed
    if known is not None and set(served.changed_candidates) == served.changed:  # every changed row came
        assert again.recomputed == 0 < served.recomputed
    elif known is not None:  # only entries whose candidates changed are computed again
        assert again.recomputed <= served.recomputed


def test_a_moved_object_is_turned_about_its_centre_then_translated(plant):
    revision = revise(plant, MoveEvent(kind="move", object="Fixture1", translate=(1.0, 0.0, 0.0),
                                       rotate_deg=(0.0, 0.0, 90.0)), 1)
    before = next(o for o in plant.scene.objects if o.name == "Fixture1").mesh
    after = next(o for o in revision.problem.scene.objects if o.name == "Fixture1").mesh
    np.testing.assert_allclose(after.bounds.mean(axis=0), before.bounds.mean(axis=0) + [1.0, 0.0, 0.0], atol=1e-9)
    extent_before, extent_after = np.ptp(before.bounds, axis=0), np.ptp(after.bounds, axis=0)
    np.testing.assert_allclose(extent_after[[1, 0, 2]], extent_before, atol=1e-9)  # x and y swapped by 90 deg


def test_sight_lines_cross_a_box_between_and_not_one_beside():
    target = np.array([[[4.0, -0.5, 0.0], [5.0, 0.5, 1.0]]])  # a unit box 4 m along x from the camera
    camera = np.zeros((1, 3))
    between = np.array([[2.0, -0.1, 0.4], [2.2, 0.1, 0.6]])
    beside = np.array([[2.0, 1.5, 0.0], [2.2, 1.7, 1.0]])  # the hull's half-width at x = 2.1 is ~0.26 m
    behind = np.array([[-2.2, -0.1, 0.4], [-2.0, 0.1, 0.6]])
    assert _sight_lines_cross(camera, target, 10.0, between)[0]
    assert not _sight_lines_cross(camera, target, 10.0, beside)[0]
    assert not _sight_lines_cross(camera, target, 10.0, behind)[0]
    assert not _sight_lines_cross(camera, target, 3.0, between)[0]  # the target is out of reach


def test_sight_lines_cross_wherever_a_sampled_sight_line_does():
    """Conservative: a segment from the camera to a point of the target box that passes through the
    region (sampled) means True, on random boxes."""
    rng, said = np.random.default_rng(7), []
    for _ in range(300):
        camera = rng.uniform(-3, 3, (1, 3))
        low = rng.uniform(-3, 3, (2, 3))
        boxes = np.stack([low, low + rng.uniform(0.05, 1.5, (2, 3))], axis=1)
        corner = camera[0] + rng.uniform(0, 1) * (boxes[0].mean(axis=0) - camera[0]) + rng.normal(0, 0.6, 3)
        region = np.stack([corner, corner + rng.uniform(0.05, 0.6, 3)])  # near the line to the first box
        ends = np.concatenate([rng.uniform(b[0], b[1], (200, 3)) for b in boxes])
        t = rng.uniform(0, 1, (len(ends), 50, 1))
        points = camera[0] + t * (ends[:, None, :] - camera[0])
        crossed = np.all((points >= region[0]) & (points <= region[1]), axis=2).any()
        said.append(_sight_lines_cross(camera, boxes, 100.0, region)[0])
        assert said[-1] or not crossed
    assert 0.1 < np.mean(said) < 0.9  # both answers are tried


def test_a_moved_fixture_computes_again_only_the_candidates_looking_past_it(plant):
    """Of the candidates whose reach comes to the fixture, only those whose sight lines may cross it."""
    from scene.revision import _reaches

    revision = revise(plant, MoveEvent(kind="move", object="Fixture1", translate=(0.4, -0.3, 0.0)), 1)
    box = next(o.mesh.bounds for o in plant.scene.objects if o.name == "Fixture1")
    region = np.stack([box[0], box[1] + [0.4, 0.0, 0.0]])
    region[0, 1] -= 0.3
    reaching = sum(int(_reaches(m.candidates, m, region).sum()) for m in plant.models.values())
    assert 0 < revision.recomputed < reaching


@pytest.mark.parametrize("target", [False, True], ids=["obstacle", "target"])
def test_an_added_object_is_planned_for(plant, tmp_path, target):
    box = trimesh.creation.box((0.4, 0.4, 0.4))
    box.export(tmp_path / "crate.stl")
    event = AddEvent(kind="add", object="Crate", mesh=str(tmp_path / "crate.stl"), target=target,
                     translate=(1.0, 1.0, 0.2))
    revision = revise(plant, event, 1)
    names = revision.problem.scene.targets.names
    assert ("Crate" in names) == target
    assert_same_tables(revision, plant)


@pytest.mark.parametrize("event, wrong", [
    (MoveEvent(kind="move", object="Fixture9"), "no object 'Fixture9'"),
    (RemoveEvent(kind="remove", object="Nothing"), "no object 'Nothing'"),
    (AddEvent(kind="add", object="Table1", mesh="x.stl"), "exists already"),
    (AddEvent(kind="add", object="Crate", mesh="/nonexistent/crate.stl"), "no such file"),
])
def test_a_bad_event_is_one_line(plant, event, wrong):
    with pytest.raises(InputError, match=wrong):
        revise(plant, event, 1)


def test_the_last_target_cannot_be_removed(tmp_path):
    problem = build_problem(load_scenario(SCENARIOS / "cube_two_cameras.yaml"))
    target = problem.scene.targets.names[0]
    with pytest.raises(InputError, match="no target object left"):
        revise(problem, RemoveEvent(kind="remove", object=target), 1)


def test_a_revision_whose_notice_never_came_is_taken_whole_from_its_token(monkeypatch):
    """A camera whose link was down when a revision's notice came sees the revision's liveliness token when
    its link is back: after NOTICE_WAIT_S without the notice, it takes the revision as one that may have
    changed everything (its tables and neighbourhood fetched again); a notice that comes in time wins."""
    import time

    import scene.event_feed as feed

    watch = RevisionWatch(_NoBus(), "s")
    watch.take(RevisionNotice(revision=1, event="one", changed_entries=[0]).model_dump_json().encode(), None)
    now = time.monotonic()
    watch.token_seen("2", now)
    assert watch.newer_than(1) is None  # its notice may be on its way
    watch.token_seen("not a number", now)
    assert watch.dropped == 1
    monkeypatch.setattr(feed, "NOTICE_WAIT_S", 0.0)
    missed = watch.newer_than(1)
    assert missed.revision == 2 and missed.targets_changed and missed.missed
    watch.take(RevisionNotice(revision=2, event="two", changed_entries=[3]).model_dump_json().encode(), None)
    heard = watch.newer_than(1)
    assert heard.revision == 2 and heard.changed_entries == [3] and not heard.targets_changed and not heard.missed
