"""Case bases: per-agent files that survive corruption, exact and rigid-motion matching, learning that
shortens a repeated negotiation, and a new camera beside experienced ones."""
from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest
import trimesh

import launcher
from launch.run import run
from casebase.matching import kabsch, recall
from scene.signature import Signature, signature_of
from casebase.store import SCHEMA_VERSION, Case, CaseBase
from scene.errors import InputError
from conftest import ROOT, bundled, write_scenario
from scene.model import load_scene
from scene.scenario import load_scenario

LEARNING = ROOT / "scenarios" / "learning.yaml"


def signature(name: str):
    return signature_of(load_scene(load_scenario(ROOT / "scenarios" / f"{name}.yaml")))


def test_kabsch_recovers_a_rigid_motion():
    rng = np.random.default_rng(5)
    points = rng.normal(size=(5, 3))
    rotation = trimesh.transformations.rotation_matrix(0.7, [0.3, -0.2, 0.9])[:3, :3]
    moved = points @ rotation.T + [0.8, 0.6, -0.1]
    found_rotation, found_translation = kabsch(points, moved)
    np.testing.assert_allclose(found_rotation, rotation, atol=1e-9)
    np.testing.assert_allclose(found_translation, [0.8, 0.6, -0.1], atol=1e-9)


def test_translated_and_rotated_scenes_match_and_map_the_camera():
    stored = signature("learning")
    case = Case(stored, (1.0, -2.0, 1.5), "Target2", 40.0)
    for name, expected in (("learning_translated", lambda p: p + [0.8, 0.6, 0.0]),
                           ("learning_rotated", lambda p: trimesh.transform_points(
                               [p], trimesh.transformations.rotation_matrix(np.radians(30), [0, 0, 1]))[0])):
        current = signature(name)
        assert current.same_scene(stored)
        found = recall([case], current)
        np.testing.assert_allclose(found.position, expected(np.array(case.position)), atol=1e-6)


def test_a_different_scene_does_not_match():
    assert not signature("multi_target_2cams").same_scene(signature("learning"))
    assert recall([Case(signature("learning"), (0, 0, 1), "Target1", 1.0)], signature("multi_target_2cams")) is None


def test_the_same_targets_among_changed_occluders_are_recalled():
    stored, changed = signature("learning"), signature("learning_changed")
    assert not changed.same_scene(stored)  # the thesis's exact match would not recall it
    found = recall([Case(stored, (1.0, -2.0, 1.5), "Target2", 40.0)], changed)
    assert found is not None and found.agreement == 0.0  # the crate moved; the bin and wall are new
    np.testing.assert_allclose(found.position, [1.0, -2.0, 1.5], atol=1e-9)  # the targets did not move


def _scene(rng: np.random.Generator, k: int) -> Signature:
    """Scene k: two or three targets and two occluders of their own names and shapes, placed at random."""
    n_targets = 2 + k % 2
    names = [f"Part{k}-{t}" for t in range(n_targets)] + [f"Fixture{k}-{o}" for o in range(2)]
    order = np.argsort(names)
    counts = rng.integers(8, 2000, size=(len(names), 2))
    return Signature(tuple(np.array(names)[order]), counts[order], rng.uniform(0.1, 2.0, len(names))[order],
                     rng.uniform(-2, 2, size=(len(names), 3))[order], tuple(sorted(names[:n_targets])))


def _moved(signature_: Signature, angle: float, shift) -> Signature:
    rotation = trimesh.transformations.rotation_matrix(angle, [0, 0, 1])[:3, :3]
    return Signature(signature_.names, signature_.counts, signature_.areas,
                     signature_.centroids @ rotation.T + shift, signature_.targets)


def _changed(signature_: Signature, rng: np.random.Generator) -> Signature:
    """One occluder moved 1.3 m, one more (a box that was not there) added."""
    centroids = signature_.centroids.copy()
    occluder = next(i for i, name in enumerate(signature_.names) if name not in signature_.targets)
    centroids[occluder] += [1.3, 0.0, 0.0]
    names = signature_.names + ("ZBin",)
    return Signature(names, np.vstack([signature_.counts, [[8, 12]]]), np.append(signature_.areas, 0.96),
                     np.vstack([centroids, rng.uniform(-2, 2, size=(1, 3))]), signature_.targets)


def test_a_case_base_of_many_scenes_recalls_each_for_its_own_scene_only():
    rng = np.random.default_rng(18)
    scenes = [_scene(rng, k) for k in range(24)]
    cases = [Case(scene, (float(k), 0.5, 1.0), scene.targets[0], 10.0) for k, scene in enumerate(scenes)]
    for k, scene in enumerate(scenes):
        angle, shift = rng.uniform(-np.pi, np.pi), rng.uniform(-1, 1, size=3) * [1, 1, 0]
        carried = trimesh.transformations.rotation_matrix(angle, [0, 0, 1])[:3, :3] @ [k, 0.5, 1.0] + shift
        for variant, expected in ((scene, [k, 0.5, 1.0]), (_moved(scene, angle, shift), carried),
                                  (_changed(scene, rng), [k, 0.5, 1.0])):
            found = recall(cases, variant)
            assert found is not None and found.case is cases[k], k
            np.testing.assert_allclose(found.position, expected, atol=1e-6)
    assert recall(cases, _scene(np.random.default_rng(99), 100)) is None  # an unrelated scene


def test_only_the_scene_as_it_stood_is_a_repeat():
    """Recall.unmoved: the case's own scene is a repeat; the same scene moved, or with an occluder moved
    or added, is not (its stored arrangement is then carried and settled, not taken as it was)."""
    rng = np.random.default_rng(7)
    scene = _scene(rng, 2)
    case = Case(scene, (0.5, 0.5, 1.0), scene.targets[0], 1.0)
    assert recall([case], scene).unmoved(scene)
    for variant in (_moved(scene, 0.3, [0.5, 0.0, 0.0]), _moved(scene, 0.0, [0.2, 0.0, 0.0]), _changed(scene, rng)):
        found = recall([case], variant)
        assert found is not None and not found.unmoved(variant)


def test_the_case_whose_occluders_agree_wins():
    rng = np.random.default_rng(3)
    scene = _scene(rng, 1)
    elsewhere = Case(_changed(scene, rng), (0.0, 0.0, 1.0), scene.targets[0], 1.0)  # stored among other occluders
    same = Case(scene, (1.0, 1.0, 1.0), scene.targets[0], 1.0)
    for cases in ([elsewhere, same], [same, elsewhere]):
        found = recall(cases, scene)
        assert found.case is same and found.agreement == 1.0


def test_case_base_round_trip(tmp_path):
    base = CaseBase(tmp_path / "cam-1.sqlite")
    base.add(Case(signature("learning"), (1.0, 2.0, 3.0), "Target1", 12.5))
    base.close()
    again = CaseBase(tmp_path / "cam-1.sqlite")
    (case,) = again.cases()
    assert case.position == (1.0, 2.0, 3.0) and case.target == "Target1" and case.signature.same_scene(signature("learning"))
    again.close()


def test_a_schema_1_file_is_upgraded_and_keeps_its_cases(tmp_path):
    path = tmp_path / "cam-1.sqlite"
    db = sqlite3.connect(path)
    db.executescript(
        "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);"
        "CREATE TABLE cases (case_id INTEGER PRIMARY KEY, signature TEXT NOT NULL, position TEXT NOT NULL,"
        " target TEXT NOT NULL, utility REAL NOT NULL, solution TEXT NOT NULL, created REAL NOT NULL);")
    db.executemany("INSERT INTO meta VALUES (?, ?)", [("kind", "vantage-casebase"), ("schema_version", "1")])
    db.execute("INSERT INTO cases (signature, position, target, utility, solution, created) VALUES (?, ?, ?, ?, ?, ?)",
               (json.dumps(signature("learning").to_json()), "[1.0, 2.0, 3.0]", "Target1", 12.5, "{}", 0.0))
    db.commit()
    db.close()
    base = CaseBase(path)
    (case,) = base.cases()
    assert case.position == (1.0, 2.0, 3.0) and case.arrangement == ()
    base.add(Case(signature("learning"), (0.0, 0.0, 1.0), "Target1", 3.0, (("cam-1", (0.0, 0.0, 1.0), "Target1"),)))
    assert base.cases()[1].arrangement == (("cam-1", (0.0, 0.0, 1.0), "Target1"),)
    base.close()


def foreign(path):
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE recipes (name TEXT)")
    db.commit()
    db.close()


def newer(path):
    CaseBase(path).close()
    db = sqlite3.connect(path)
    db.execute("UPDATE meta SET value = ? WHERE key = 'schema_version'", (str(SCHEMA_VERSION + 1),))
    db.commit()
    db.close()


SPOILED = pytest.mark.parametrize("spoil", [lambda p: p.write_bytes(b"\x00garbage" * 100), foreign, newer],
                                ids=["corrupt", "foreign", "newer-schema"])
"""No SQLite file, an SQLite file that is no case base, a case base of a newer schema."""


@SPOILED
def test_unusable_file_warns_and_starts_fresh(tmp_path, caplog, spoil):
    path = tmp_path / "cam-1.sqlite"
    spoil(path)
    base = CaseBase(path)
    assert base.cases() == []
    assert [r.levelname for r in caplog.records if "moved to" in r.getMessage()] == ["WARNING"]
    assert list(tmp_path.glob("cam-1.sqlite.unusable-*"))
    base.close()


@SPOILED
def test_listing_an_unusable_file_changes_nothing(tmp_path, capsys, spoil):
    path = tmp_path / "cam-1.sqlite"
    spoil(path)
    before = path.read_bytes()
    assert launcher.main(["casebase", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1 and str(path) in err
    assert path.read_bytes() == before and sorted(tmp_path.iterdir()) == [path]


def test_listing_an_old_schema_upgrades_a_copy_only(tmp_path, capsys):
    path = tmp_path / "cam-1.sqlite"
    CaseBase(path).close()
    db = sqlite3.connect(path)
    db.executescript("UPDATE meta SET value = '2' WHERE key = 'schema_version';"
                     "ALTER TABLE cases DROP COLUMN saved; ALTER TABLE cases DROP COLUMN recalled;"
                     "ALTER TABLE cases DROP COLUMN messages; ALTER TABLE cases DROP COLUMN coverage;")
    db.execute("INSERT INTO cases (signature, position, target, utility, solution, created) VALUES (?, ?, ?, ?, ?, ?)",
               (json.dumps(signature("learning").to_json()), "[1.0, 2.0, 3.0]", "Target1", 12.5, "{}", 0.0))
    db.commit()
    db.close()
    before = path.read_bytes()
    assert launcher.main(["casebase", str(path)]) == 0
    (row,) = capsys.readouterr().out.splitlines()[1:]
    assert row.split()[:2] == ["cam-1", "1"] and path.read_bytes() == before


def test_a_case_base_in_a_folder_that_cannot_be_made_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(InputError, match="--casebase"):
        CaseBase(blocker / "cases" / "cam-1.sqlite")


def _negotiation(out) -> tuple[int, dict]:
    """A run's negotiation messages (liveness traffic aside: it follows the machine's load) and result."""
    result = json.loads((out / "result.json").read_text())
    return result["messages"]["total"] - result["messages"]["liveness"], result


@pytest.mark.parametrize("protocol", ["global", "local"])
def test_learning_shortens_a_repeat_and_a_new_camera_joins(tmp_path, shared_bus, protocol):
    """A repeat starts from the stored arrangement: under the global protocol at most 0.4 of the first
    run's messages; under the local one (whose first run is already half as long) its floor, an FVL, an
    FP and a TERM a camera."""
    casebase = tmp_path / "cases"
    data = bundled("learning")
    data["negotiation"] = {**data.get("negotiation", {}), "protocol": protocol}
    scenario = str(write_scenario(tmp_path, data, "learning.yaml"))
    assert run(scenario, out=str(tmp_path / "first"), casebase=str(casebase), connect=shared_bus) == 0
    first, first_result = _negotiation(tmp_path / "first")
    assert sorted(p.name for p in casebase.glob("*.sqlite")) == ["cam-1.sqlite", "cam-2.sqlite", "cam-3.sqlite"]
    assert run(scenario, out=str(tmp_path / "repeat"), casebase=str(casebase), connect=shared_bus) == 0
    repeat, repeat_result = _negotiation(tmp_path / "repeat")
    assert repeat <= 0.4 * first if protocol == "global" else repeat == 3 * 3
    assert repeat_result["coverage"]["all"] >= first_result["coverage"]["all"] - 1e-12
    # a fourth camera with an empty case base negotiates beside the three experienced ones
    assert run(scenario, agents=4, out=str(tmp_path / "four"), casebase=str(casebase), connect=shared_bus) == 0
    _, four = _negotiation(tmp_path / "four")
    assert [a["status"] for a in four["agents"]] == ["final"] * 4
    assert (casebase / "cam-4.sqlite").exists()


def test_a_similar_scene_is_learned_from_and_the_case_base_says_what_it_saved(tmp_path, shared_bus, capsys):
    """The learning scene's targets among changed occluders (the crate moved 1.3 m, a bin and a rotated
    wall added): the case of the learning scene is recalled, checked, and shortens the negotiation."""
    changed = ROOT / "scenarios" / "learning_changed.yaml"
    casebase = tmp_path / "cases"
    assert run(str(LEARNING), out=str(tmp_path / "first"), casebase=str(casebase), connect=shared_bus) == 0
    first, _ = _negotiation(tmp_path / "first")
    assert run(str(changed), out=str(tmp_path / "fresh"), casebase=str(tmp_path / "none"), connect=shared_bus) == 0
    fresh, fresh_result = _negotiation(tmp_path / "fresh")
    assert run(str(changed), out=str(tmp_path / "learned"), casebase=str(casebase), connect=shared_bus) == 0
    learned, learned_result = _negotiation(tmp_path / "learned")
    assert learned < fresh
    assert learned_result["coverage"]["all"] >= fresh_result["coverage"]["all"] - 0.01
    base = CaseBase(casebase / "cam-1.sqlite")
    stored, recalled = base.cases()
    base.close()
    assert stored.messages == first and stored.saved == first - learned and stored.recalled is not None
    assert recalled.messages == learned and recalled.saved is None
    assert recalled.coverage == learned_result["coverage"]["all"]
    capsys.readouterr()
    assert launcher.main(["casebase", str(casebase)]) == 0
    listing = capsys.readouterr().out.splitlines()
    assert len(listing) == 1 + 3 * 2 and all("Target1,Target2,Target3" in line for line in listing[1:])


def test_a_case_base_locked_at_the_end_costs_the_lesson_not_the_report(tmp_path, shared_bus):
    """Every agent's case base is locked (another writer holds it) once the agents are READY: their
    negotiation ends as it would, each reports FINAL, and what is lost is only the case they learn."""
    import threading
    import time

    from conftest import logs_ready, slow_scenario

    scenario, out, casebase = slow_scenario(tmp_path), tmp_path / "out", tmp_path / "cases"
    agents = ["cam-1", "cam-2", "cam-3"]
    holders: list[sqlite3.Connection] = []

    def lock_when_ready():
        if logs_ready(out / "logs", agents, time.monotonic() + 120):
            for name in agents:
                holder = sqlite3.connect(casebase / f"{name}.sqlite", isolation_level=None, check_same_thread=False)
                holder.execute("BEGIN EXCLUSIVE")
                holders.append(holder)

    locker = threading.Thread(target=lock_when_ready)
    locker.start()
    try:
        code = run(str(scenario), out=str(out), casebase=str(casebase), connect=shared_bus)
    finally:
        locker.join()
        for holder in holders:
            holder.close()
    result = json.loads((out / "result.json").read_text())
    assert len(holders) == 3 and code == 0
    assert [a["status"] for a in result["agents"]] == ["final"] * 3
    for name in agents:
        assert "the arrangement is not learned" in (out / "logs" / f"{name}.log").read_text()
        base = CaseBase(casebase / f"{name}.sqlite")
        assert base.cases() == []
        base.close()
