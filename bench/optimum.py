"""Exact-optimum benchmark on a fine open mesh: a noisy subdivided sphere open at the bottom (~17k
facets, as a scan is), 4 cameras, against sequential greedy measured in the same run.

    .venv/bin/python bench/optimum.py [--time-limit 60]

Reports facet groups, actions kept, the incumbent, the certified bound, the gap and the time; goal:
within 60 s no worse than greedy with a gap <= 3%.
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


def main(time_limit_s: float) -> None:
    with tempfile.TemporaryDirectory() as folder:
        problem = build_problem(load_scenario(open_scan(Path(folder))))
        instance = instance_of(problem)
    facets = len(instance.areas)
    started = time.perf_counter()
    greedy = covered_share(instance, greedy_actions(instance))
    greedy_s = time.perf_counter() - started
    print(f"open scan: {facets:,} facets, {sum(len(p) for p in instance.positions)} candidates, "
          f"{sum(instance.count)} cameras; greedy {greedy:.4f} in {greedy_s:.2f} s")
    for gap in (0.03, 0.0):
        solution = solve_coverage(instance, time_limit_s=time_limit_s, gap=gap)
        print(f"optimum (stop at gap {gap:.0%}, limit {time_limit_s:.0f} s): {solution.groups:,} facet groups, "
              f"{solution.actions_kept} actions kept; coverage {solution.share:.4f} ({solution.share / greedy:.3f}x "
              f"greedy), bound {solution.bound:.4f}, gap {solution.gap:.2%}, optimal {solution.optimal}, "
              f"{solution.seconds:.1f} s (goal: >= greedy, gap <= 3% within 60 s)")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=60.0)
    main(parser.parse_args().time_limit)
