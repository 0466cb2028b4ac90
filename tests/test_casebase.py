"""Case bases: per-agent files that survive corruption, exact and rigid-motion matching, learning that
shortens a repeated negotiation, and a new camera beside experienced ones."""
from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest
import trimesh

from launch.run import run
from casebase.matching import kabsch, recall
from scene.signature import signature_of
from casebase.store import SCHEMA_VERSION, Case, CaseBase
from conftest import ROOT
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


@pytest.mark.parametrize("spoil", [lambda p: p.write_bytes(b"\x00garbage" * 100), foreign, newer],
                         ids=["corrupt", "foreign", "newer-schema"])
def test_unusable_file_warns_and_starts_fresh(tmp_path, capsys, spoil):
    path = tmp_path / "cam-1.sqlite"
    spoil(path)
    base = CaseBase(path)
    assert base.cases() == []
    assert "warning: case base" in capsys.readouterr().err
    assert list(tmp_path.glob("cam-1.sqlite.unusable-*"))
    base.close()


def messages(out) -> tuple[int, dict]:
    result = json.loads((out / "result.json").read_text())
    return result["messages"]["total"], result


def test_learning_shortens_a_repeat_and_a_new_camera_joins(tmp_path, shared_bus):
    casebase = tmp_path / "cases"
    assert run(str(LEARNING), out=str(tmp_path / "first"), casebase=str(casebase), connect=shared_bus) == 0
    first, first_result = messages(tmp_path / "first")
    assert sorted(p.name for p in casebase.glob("*.sqlite")) == ["cam-1.sqlite", "cam-2.sqlite", "cam-3.sqlite"]
    assert run(str(LEARNING), out=str(tmp_path / "repeat"), casebase=str(casebase), connect=shared_bus) == 0
    repeat, repeat_result = messages(tmp_path / "repeat")
    assert repeat <= 0.4 * first
    assert repeat_result["coverage"]["all"] >= first_result["coverage"]["all"] - 1e-12
    # a fourth camera with an empty case base negotiates beside the three experienced ones
    assert run(str(LEARNING), agents=4, out=str(tmp_path / "four"), casebase=str(casebase),
               connect=shared_bus) == 0
    _, four = messages(tmp_path / "four")
    assert [a["status"] for a in four["agents"]] == ["final"] * 4
    assert (casebase / "cam-4.sqlite").exists()
