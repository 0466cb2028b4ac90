"""Exact-optimum benchmark on instances like users' parts: a noisy open scan (~17k facets, 496
candidates), a lobed one (1,177 candidates), and a 14-part STEP assembly seen by 3 datasheet cameras
(3,210 candidates), each against greedy and the agents measured in the same run.

    .venv/bin/python bench/optimum.py [--time-limit 60]

Reports facet groups, actions kept, greedy, the agents (and their run's certificate), the optimum, its
certified bound and what proved it, the gap and the wall time; goals: the gap <= 3% within the limit,
the solve back within the limit + 2 s, the agents >= 0.99 of the best known.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "scenarios"))

from planning.instance import covered_share, greedy_actions, instance_of  # noqa: E402
from planning.optimum import solve_coverage  # noqa: E402
from scene.problem import build_problem  # noqa: E402
from scene.scenario import load_scenario  # noqa: E402

OPTICS = {"focal_length": 0.012, "aperture": 0.003, "image_distance": 0.01207, "image_min_dim": 0.0048,
          "blur_circle": 1e-5, "pixel_size": 1e-5, "min_edge_pixels": 2}


def open_scan(folder: Path) -> Path:
    """The scan and its scenario (coverage, 4 cameras in a 4 x 4 x 2 m box, 0.4 m voxels)."""
    import trimesh
    import yaml

    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.3)
    mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.triangles_center[:, 2] > -0.21], process=False)
    mesh.remove_unreferenced_vertices()
    mesh.vertices += np.random.default_rng(3).normal(0.0, 0.004, mesh.vertices.shape)
    mesh.apply_translation([0.0, 0.0, 0.5]).export(folder / "scan.obj")
    data = {"name": "scan", "seed": 1, "scene": {"file": "scan.obj", "targets": ["*"]}, "utility": {"mode": "coverage"},
            "cameras": [{"id": "cam", "count": 4, "range_of_motion": {"min": [-2, -2, 0.2], "max": [2, 2, 2.2]},
                         "voxel_size": 0.4, "body_radius": 0.05, "optics": OPTICS}]}
    (folder / "scan.yaml").write_text(yaml.safe_dump(data))
    return folder / "scan.yaml"


def bumpy_scan(folder: Path) -> Path:
    """A real-looking open scan and its scenario: a sphere open at the bottom, its surface raised and
    sunk in lobes (as a part's is) and noisy, ~17k facets; 4 cameras, 0.3 m voxels (>= 1,000 candidates,
    as a scan bench by a user had)."""
    import trimesh
    import yaml

    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.3)
    mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.triangles_center[:, 2] > -0.21], process=False)
    mesh.remove_unreferenced_vertices()
    x, y, z = (mesh.vertices / 0.3).T
    lobes = 1.0 + 0.12 * np.sin(5 * np.arctan2(y, x)) * np.cos(3 * np.arccos(np.clip(z, -1, 1))) + 0.06 * x * y
    mesh.vertices *= lobes[:, None]
    mesh.vertices += np.random.default_rng(5).normal(0.0, 0.003, mesh.vertices.shape)
    mesh.apply_translation([0.0, 0.0, 0.5]).export(folder / "bumpy.obj")
    data = {"name": "bumpy-scan", "seed": 1, "scene": {"file": "bumpy.obj", "targets": ["*"]},
            "utility": {"mode": "coverage"},
            "cameras": [{"id": "cam", "count": 4, "range_of_motion": {"min": [-2, -2, 0.2], "max": [2, 2, 2.2]},
                         "voxel_size": 0.3, "body_radius": 0.05, "optics": OPTICS}]}
    (folder / "bumpy.yaml").write_text(yaml.safe_dump(data))
    return folder / "bumpy.yaml"


ASSEMBLY = [  # name, min corner, max corner (mm): a fixture plate, two L brackets with gussets, bolts, a shaft
    ("Plate", (-150, -100, 0), (150, 100, 10)),
    ("Bracket1Foot", (-95, -40, 10), (-50, 40, 18)), ("Bracket1Web", (-95, -40, 18), (-87, 40, 90)),
    ("Bracket1Gusset", (-87, -4, 18), (-65, 4, 50)),
    ("Bracket2Foot", (50, -40, 10), (95, 40, 18)), ("Bracket2Web", (87, -40, 18), (95, 40, 90)),
    ("Bracket2Gusset", (65, -4, 18), (87, 4, 50)),
    ("Bolt1", (-75, -34, 18), (-67, -26, 30)), ("Bolt2", (-75, 26, 18), (-67, 34, 30)),
    ("Bolt3", (67, -34, 18), (75, -26, 30)), ("Bolt4", (67, 26, 18), (75, 34, 30)),
    ("Shaft", (-87, -7, 60), (87, 7, 74)),
    ("Block1", (-145, 55, 10), (-110, 95, 70)), ("Block2", (110, -95, 10), (145, -55, 70)),
]
DATASHEET = {"sensor": {"width_px": 2448, "height_px": 2048, "pixel_size": 3.45e-6},
             "lens": {"focal_length": 0.016, "f_number": 8, "focus_distance": 0.3},
             "blur_pixels": 2, "min_edge_pixels": 2}
"""A machine-vision camera (5 MP, 3.45 um pixels, 16 mm lens at f/8 focused at 0.3 m)."""


def step_assembly(folder: Path) -> Path:
    """A STEP assembly of 14 parts (mm) and its scenario: the two brackets (3 parts each) are the targets,
    3 datasheet cameras 0.3 m away, 0.04 m voxels."""
    import yaml
    from step_boxes import step_boxes

    (folder / "assembly.step").write_text(step_boxes(ASSEMBLY, "mm"))
    data = {"name": "step-assembly", "seed": 1,
            "scene": {"file": "assembly.step", "targets": [n for n, _, _ in ASSEMBLY if n.startswith("Bracket")]},
            "utility": {"mode": "coverage"},
            "cameras": [{"id": "cam", "count": 3, "range_of_motion": {"min": [-0.4, -0.35, 0.05], "max": [0.4, 0.35, 0.4]},
                         "voxel_size": 0.04, "body_radius": 0.03, "optics": DATASHEET}]}
    (folder / "assembly.yaml").write_text(yaml.safe_dump(data))
    return folder / "assembly.yaml"


def _agents(scenario: Path, folder: Path) -> dict:
    """The agents' arrangement (``vantage simulate``: the cores of ``vantage run``, which it equals
    fault-free) and its certificate, as result.json has them."""
    import json

    import launcher

    out = folder / f"{scenario.stem}-agents"
    if launcher.main(["simulate", str(scenario), "--out", str(out)]) != 0:
        raise RuntimeError(f"vantage simulate {scenario} failed")
    return json.loads((out / "result.json").read_text())


def bench(name: str, make, folder: Path, time_limit_s: float) -> None:
    scenario = make(folder)
    instance = instance_of(build_problem(load_scenario(scenario)))
    started = time.perf_counter()
    greedy = covered_share(instance, greedy_actions(instance))
    greedy_s = time.perf_counter() - started
    agents = _agents(scenario, folder)
    started = time.perf_counter()
    solution = solve_coverage(instance, time_limit_s=time_limit_s)
    wall = time.perf_counter() - started
    best = max(solution.share, agents["coverage"]["all"], greedy)
    print(f"{name}: {len(instance.areas):,} facets, {sum(len(p) for p in instance.positions):,} candidates, "
          f"{sum(instance.count)} cameras; {solution.groups:,} facet groups, {solution.actions_kept} actions kept\n"
          f"  greedy {greedy:.4f} ({greedy_s:.1f} s); agents {agents['coverage']['all']:.4f} = "
          f"{agents['coverage']['all'] / best:.3f} of the best known (goal >= 0.99), their certificate "
          f"{agents['bound']:.4f} by {agents['bound_method']}\n"
          f"  optimum {solution.share:.4f}, bound {solution.bound:.4f} by {solution.bound_method}, gap "
          f"{solution.gap:.2%} (goal <= 3%), optimal {solution.optimal}; {wall:.1f} s for a limit of "
          f"{time_limit_s:.0f} s (goal <= limit + 2 s)", flush=True)


def main(time_limit_s: float) -> None:
    with tempfile.TemporaryDirectory() as folder:
        for name, make in (("open scan", open_scan), ("lobed open scan", bumpy_scan),
                           ("STEP assembly", step_assembly)):
            bench(name, make, Path(folder), time_limit_s)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=60.0)
    main(parser.parse_args().time_limit)
