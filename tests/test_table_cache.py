"""The feature-table cache: a hit equals a fresh computation, any input change misses, a corrupt entry is
recomputed (never used), the folder stays within its bound, and it can be turned off."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import ROOT
from scene.feature_table import FeatureTable
from scene.problem import build_problem
from scene.scenario import load_scenario
from scene.table_cache import TableCache, cache_folder, table_key

SCENARIO = ROOT / "scenarios" / "multi_target_2cams.yaml"


@pytest.fixture
def own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("VANTAGE_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def tables_equal(a: FeatureTable, b: FeatureTable) -> bool:
    return all(np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(FeatureTable))


def test_a_hit_equals_a_fresh_computation(own_cache, monkeypatch):
    fresh = build_problem(load_scenario(SCENARIO)).features(0)
    assert len(list(own_cache.glob("*.table"))) == 1
    monkeypatch.setattr("scene.features.compute_features", lambda *a, **k: pytest.fail("recomputed on a hit"))
    cached = build_problem(load_scenario(SCENARIO)).features(0)
    assert tables_equal(fresh, cached)


def test_a_changed_input_misses(own_cache):
    problem = build_problem(load_scenario(SCENARIO))
    model = problem.models[0]
    key = table_key(problem._table_inputs(model))
    other_optics = dataclasses.replace(model.optics, aperture=model.optics.aperture * 1.01)
    assert table_key(problem._table_inputs(dataclasses.replace(model, optics=other_optics))) != key
    assert table_key(problem._table_inputs(dataclasses.replace(model, candidates=model.candidates[1:]))) != key
    shifted = dataclasses.replace(problem.scene, triangles=problem.scene.triangles + 1e-9)
    assert table_key(dataclasses.replace(problem, scene=shifted)._table_inputs(model)) != key
    assert table_key(problem._table_inputs(model)) == key
    # the scene's part hashed once gives the same keys as all the parts in one list
    assert problem._table_key(model) == key
    assert problem._table_key(model, "inspected rows") == table_key([*problem._table_inputs(model), "inspected rows"])
    assert dataclasses.replace(problem, scene=shifted)._table_key(model) != key


@pytest.mark.parametrize("damage", ["truncate", "flip", "empty"])
def test_a_corrupt_entry_is_recomputed_not_used(own_cache, damage):
    fresh = build_problem(load_scenario(SCENARIO)).features(0)
    (entry,) = own_cache.glob("*.table")
    data = entry.read_bytes()
    entry.write_bytes({"truncate": data[: len(data) // 2],
                       "flip": data[:-100] + bytes([data[-100] ^ 0xFF]) + data[-99:],
                       "empty": b""}[damage])
    again = build_problem(load_scenario(SCENARIO)).features(0)
    assert tables_equal(fresh, again)
    assert entry.read_bytes() == data  # written anew


def test_the_folder_stays_within_its_bound(tmp_path):
    problem = build_problem(load_scenario(SCENARIO))
    table = problem.features(0)
    size = len(table.to_bytes()) + 32
    cache = TableCache(tmp_path, limit_bytes=int(2.5 * size))
    for k in range(5):
        cache.put(f"{k:064x}", table)
    kept = sorted(path.stem for path in tmp_path.glob("*.table"))
    assert len(kept) == 2 and all(cache.get(key) is not None for key in kept)
    assert not list(tmp_path.glob(".*.partial"))


def test_a_folder_under_its_bound_is_scanned_once_not_at_every_write(tmp_path, monkeypatch):
    table = build_problem(load_scenario(SCENARIO)).features(0)
    scans = []
    trim = TableCache._trim
    monkeypatch.setattr(TableCache, "_trim", lambda self: scans.append(1) or trim(self))
    limit = 100 * (len(table.to_bytes()) + 32)
    for k in range(10):
        TableCache(tmp_path, limit).put(f"{k:064x}", table)  # a new handle a write, as in_force() gives
    assert len(scans) == 1 and len(list(tmp_path.glob("*.table"))) == 10


def test_no_cache_turns_it_off(own_cache, monkeypatch):
    monkeypatch.setenv("VANTAGE_NO_CACHE", "1")
    assert cache_folder() is None
    build_problem(load_scenario(SCENARIO)).features(0)
    assert not own_cache.exists()


def test_an_unwritable_cache_only_costs_time(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("VANTAGE_CACHE", str(blocker / "cache"))
    table = build_problem(load_scenario(SCENARIO)).features(0)
    assert table.n_candidates > 0


def test_a_table_trimmed_by_another_process_while_read_is_still_a_hit(own_cache, monkeypatch):
    """Between the read and the mark of recent use another process's trim removes the file."""
    fresh = build_problem(load_scenario(SCENARIO)).features(0)
    (path,) = own_cache.glob("*.table")

    def trimmed(target, *args, **kwargs):
        path.unlink()
        raise FileNotFoundError(2, "No such file or directory", str(target))

    monkeypatch.setattr("scene.table_cache.os.utime", trimmed)
    cache = TableCache(own_cache)
    assert tables_equal(cache.get(path.stem), fresh)


def test_a_failed_write_leaves_no_partial_file(own_cache, monkeypatch):
    table = build_problem(load_scenario(SCENARIO)).features(0)
    monkeypatch.setattr("scene.table_cache.os.replace", lambda *a: (_ for _ in ()).throw(OSError(28, "No space left")))
    TableCache(own_cache).put("k" * 64, table)
    assert [p.name for p in own_cache.iterdir() if p.suffix == ".partial"] == []


@pytest.mark.parametrize("damage", [None, "flip"])
def test_a_certified_bound_is_stored_and_a_damaged_one_is_solved_again(own_cache, monkeypatch, damage):
    """The relaxation's certified bound of an instance is kept beside its tables: another process (here:
    the in-process memo cleared) takes it without an LP; a damaged one is solved again, to the same bound."""
    from planning import optimum
    from planning.instance import instance_of
    instance = instance_of(build_problem(load_scenario(ROOT / "scenarios" / "cube_two_cameras.yaml", mode="coverage")))
    monkeypatch.setattr(optimum, "_RELAXED", {})
    solved = optimum.relaxation_bound(instance, 0.0)
    (stored,) = own_cache.glob(f"*{optimum.BOUND}")
    monkeypatch.setattr(optimum, "_RELAXED", {})
    data = stored.read_bytes()
    if damage:
        stored.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))
    else:
        monkeypatch.setattr(optimum, "solve_relaxation", lambda *a, **k: pytest.fail("solved again"))
    assert optimum.relaxation_bound(instance, 0.0) == solved
    assert stored.read_bytes() == data  # a damaged one written anew
