"""Resources are checked before anything starts (issue 14 item 7): a scenario that cannot fit this machine
is exit 2 with one line, before any process is spawned; the estimates are close to what is built."""
from __future__ import annotations

import math

import psutil
import pytest

import launcher
from conftest import ROOT, bundled, write_scenario
from scene.candidates import voxel_centres
from scene.problem import build_problem
from scene.resources import axis_counts, estimate_session, table_bytes, voxel_counts
from scene.scenario import load_scenario

SCENARIO = ROOT / "scenarios" / "multi_target_3cams.yaml"


def _variant(tmp_path, **camera) -> str:
    data = bundled(SCENARIO.stem)
    data["cameras"][0].update(camera)
    return str(write_scenario(tmp_path, data, "variant.yaml"))


def _refused(argv, capsys) -> str:
    children = len(psutil.Process().children(recursive=True))
    assert launcher.main(argv) == 2
    assert len(psutil.Process().children(recursive=True)) == children  # nothing was spawned
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    return lines[0]


def test_a_tiny_voxel_is_refused_before_anything_is_built(tmp_path, capsys):
    line = _refused(["run", _variant(tmp_path, voxel_size=0.0001), "--out", str(tmp_path / "out")], capsys)
    assert "cameras[0].voxel_size: 0.0001 m gives" in line and "candidate viewpoints" in line
    assert "VANTAGE_MEMORY_LIMIT_MB" in line
    assert not (tmp_path / "out" / "result.json").exists()


def test_too_many_agents_are_refused_before_any_process_starts(tmp_path, capsys):
    # voxels of 0.1 m: room for 20,000 cameras apart, not for 20,000 processes
    line = _refused(["run", _variant(tmp_path, count=20000, voxel_size=0.1), "--out", str(tmp_path / "out")], capsys)
    assert "20000 agents need about" in line


def test_the_limit_can_be_set(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("VANTAGE_MEMORY_LIMIT_MB", "50")
    line = _refused(["run", str(SCENARIO), "--out", str(tmp_path / "out")], capsys)
    assert "VANTAGE_MEMORY_LIMIT_MB=50" in line
    monkeypatch.setenv("VANTAGE_MEMORY_LIMIT_MB", "lots")
    assert "not a number of megabytes" in _refused(["run", str(SCENARIO), "--out", str(tmp_path / "out")], capsys)


def test_the_voxel_count_is_the_candidate_grid():
    camera = load_scenario(SCENARIO).cameras[0]
    box = camera.range_of_motion
    assert len(voxel_centres(box, camera.voxel_size)) == math.prod(axis_counts(box.min, box.max, camera.voxel_size))


@pytest.mark.parametrize("name", ["multi_target_3cams", "cell_16cams"])
def test_the_table_estimate_bounds_the_real_table(name):
    """Thesis mode: the full table's estimate before candidates bounds it; coverage mode: the bound before
    the inspected facets are computed (a bit per facet) bounds what they take in either layout."""
    thesis = build_problem(load_scenario(ROOT / "scenarios" / f"{name}.yaml", mode="thesis"))
    estimate = estimate_session(thesis)
    coverage = build_problem(load_scenario(ROOT / "scenarios" / f"{name}.yaml", mode="coverage"))
    targets = coverage.scene.targets
    for entry, model in thesis.models.items():
        real = thesis.features(entry).nbytes
        assert real <= estimate.table_bytes[entry] <= 3 * real  # an upper bound, not a wild one
        voxels = voxel_counts(coverage.scenario)[entry]
        bound = table_bytes(voxels, len(targets.names), targets.n_vertices, targets.n_edges, targets.n_faces, "coverage")
        rows = coverage.inspected_rows(entry)
        assert min(rows.nbytes, rows.n_actions * math.ceil(rows.n_faces / 8)) <= bound


def test_unset_negotiation_limits_fit_the_team(tmp_path):
    """A scenario without timeouts (or phi) gets a minute and 2 s up to 64 cameras, then a second a camera and a
    second of liveness per 32 (256 cameras: 256 s, 8 s: what converged here); its own numbers stand."""
    from scene.scenario import default_liveness, default_phi, default_timeout

    assert [default_timeout(n) for n in (3, 64, 256)] == [60.0, 64.0, 256.0]
    assert [default_liveness(n) for n in (3, 64, 256)] == [2.0, 2.0, 8.0]
    # coverage points are shares of the whole floor: the least worthwhile gain thins out with the team
    assert [default_phi("coverage", n) for n in (3, 16, 256)] == [0.5, 0.5, 0.03125]
    assert default_phi("thesis", 256) == 0.5
    negotiation = load_scenario(SCENARIO).spec.negotiation
    assert (negotiation.timeout_s, negotiation.liveness_timeout_s) == (60.0, 2.0)
    data = bundled(SCENARIO.stem)
    data["negotiation"] = {"timeout_s": 5, "liveness_timeout_s": 0.5}
    negotiation = load_scenario(write_scenario(tmp_path, data, "limits.yaml")).spec.negotiation
    assert (negotiation.timeout_s, negotiation.liveness_timeout_s) == (5.0, 0.5)
