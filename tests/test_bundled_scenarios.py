"""Every bundled scenario loads, has feasible candidates and a finite feature table; the scenes are
as hard as the thesis's; the generator reproduces the committed files byte for byte."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from scene.problem import build_problem
from scene.scenario import load_scenario, scenario_files

SCENARIOS = scenario_files(ROOT / "scenarios")


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_bundled_scenario_features(path):
    scenario = load_scenario(path)
    problem = build_problem(scenario)
    for entry in problem.models:
        table = problem.features(entry)
        assert table.n_candidates > 50
        mu = table.local_utility(scenario.utility.beta)
        assert np.isfinite(mu).all() and mu.max() > 10
        targets = problem.scene.targets
        single = table.inspected_matrix() @ targets.face_areas / targets.face_areas.sum()
        if path.stem != "cube_two_cameras":  # the figure 4.5 cube has no occluders by design
            assert single.max() < 0.45, f"best single viewpoint inspects {single.max():.2f} of the targets"


def test_generator_reproduces_committed_scenes(tmp_path):
    subprocess.run([sys.executable, str(ROOT / "scenarios" / "generate.py"), "--out", str(tmp_path)],
                   check=True, timeout=300)
    committed = sorted(p.relative_to(ROOT / "scenarios") for p in (ROOT / "scenarios").rglob("*")
                       if p.is_file() and p.suffix in (".yaml", ".obj", ".dxf"))
    assert committed
    for relative in committed:
        assert (tmp_path / relative).read_bytes() == (ROOT / "scenarios" / relative).read_bytes(), relative
