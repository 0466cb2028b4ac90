"""Visibility benchmark: segment tests per second over a bundled scenario's full candidate set.

    .venv/bin/python bench/visibility.py [SCENARIO]

Compared in the same run against (a) trimesh's ``mesh.ray.intersects_any``
called once per candidate (unbounded rays: a different, wrong question, but
the obvious way to write it) and (b) one plain single-threaded embreex
``OCCLUDED`` call over all segments without incident-triangle handling.
Also times the whole feature table of the largest bundled scenario and
prints the peak RSS and the projected size of a 10,000 x 2 x 5,000 table.

Then large parts, generated: a sphere of 81,920 facets (41k vertices) beside a box, and one of
1,310,720 facets (655k vertices): the self-occlusion set-up, the visibility engine alone on every
(candidate, vertex) segment, the whole feature table on the same candidates (goals: within 3x of the
engine, >= 30 M candidate-facet pairs/s, set-up < 0.5 s at 42k vertices), and the time a real
``vantage scene-server`` takes to READY on the 82k-facet part (tables computed, no cache).
"""
from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from embreex import mesh_construction, rtcore_scene  # noqa: E402

from scene.output import write_feature_table  # noqa: E402
from scene.problem import build_problem  # noqa: E402
from scene.scenario import load_scenario  # noqa: E402
from scene.visibility import SegmentOccluder  # noqa: E402


def all_segments(problem):
    """Every (candidate, target vertex) pair of camera entry 0: (camera index (n,), points (n, 3), vertex ids (n,),
    candidates (C, 3))."""
    candidates = problem.models[0].candidates
    vertices = problem.scene.targets.vertices
    cam = np.repeat(np.arange(len(candidates)), len(vertices))
    vert = np.tile(np.arange(len(vertices)), len(candidates))
    return cam, vertices[vert], vert, candidates


def timed(function, repeat: int = 3) -> tuple[float, object]:
    best, value = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        value = function()
        best = min(best, time.perf_counter() - start)
    return best, value


def bench_trimesh_loop(problem, candidates, limit: int) -> float:
    import trimesh

    mesh = trimesh.Trimesh(problem.scene.triangles.reshape(-1, 3), np.arange(len(problem.scene.triangles) * 3).reshape(-1, 3),
                           process=False)
    vertices = problem.scene.targets.vertices
    subset = candidates[:limit]
    start = time.perf_counter()
    for camera in subset:
        directions = vertices - camera
        mesh.ray.intersects_any(np.repeat(camera[None], len(vertices), axis=0), directions)
    return len(subset) * len(vertices) / (time.perf_counter() - start)


def bench_plain_embree(problem, cameras, points) -> float:
    embree = rtcore_scene.EmbreeScene(robust=True)
    mesh_construction.TriangleMesh(embree, problem.scene.triangles.astype(np.float32))
    delta = points - cameras
    length = np.linalg.norm(delta, axis=1)
    origins = cameras.astype(np.float32)
    directions = (delta / length[:, None]).astype(np.float32)
    tfar = (length * (1 - 1e-6)).astype(np.float32)
    seconds, _ = timed(lambda: embree.run(origins, directions, dists=tfar, query="OCCLUDED"))
    return len(cameras) / seconds


def main(scenario_path: Path, largest: Path) -> None:
    problem = build_problem(load_scenario(scenario_path))
    camera_index, points, vertex_ids, candidates = all_segments(problem)
    cameras = candidates[camera_index]
    occluder = SegmentOccluder(problem.scene)
    seconds, blocked = timed(lambda: occluder.occluded(candidates, camera_index, vertex_ids))
    ours = len(cameras) / seconds
    plain = bench_plain_embree(problem, cameras, points)
    loop = bench_trimesh_loop(problem, candidates, limit=200)
    print(f"scenario {scenario_path.name}: {len(candidates)} candidates x {problem.scene.targets.n_vertices} "
          f"vertices = {len(cameras):,} segments, {len(problem.scene.triangles):,} scene triangles, "
          f"{blocked.mean():.1%} blocked")
    print(f"{'method':<36}{'segments/s':>14}{'ratio':>8}")
    for name, rate in (("vantage SegmentOccluder", ours), ("plain embreex OCCLUDED (1 call)", plain),
                       ("trimesh intersects_any per camera", loop)):
        print(f"{name:<36}{rate / 1e6:>12.2f} M{rate / loop:>8.2f}")
    print(f"vantage / trimesh loop: {ours / loop:.2f}x   vantage / plain embreex: {ours / plain:.2f}x")

    problem = build_problem(load_scenario(largest))
    seconds, table = timed(lambda: problem.features_at(problem.models[0], problem.models[0].candidates), repeat=1)
    targets = problem.scene.targets
    print(f"feature table of {largest.name}: {table.n_candidates} candidates x {table.n_targets} targets x "
          f"{targets.n_vertices} vertices in {seconds:.2f} s, {table.nbytes / 1e6:.1f} MB")
    bits = 10_000 * 2 * (3 * 5_000 + 2 * 15_000 + 10_000) / 8 + 10_000 * 10_000 / 8
    print(f"projected 10,000 x 2 x 5,000-vertex table (packed): {bits / 2**20:.0f} MiB")
    print(f"peak RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


LARGE = {"82k facets": 6, "1.3M facets": 8}
"""Icosphere subdivisions of each large part."""


def large_part(folder: Path, subdivisions: int) -> Path:
    """A scenario (coverage, 4 cameras, ~100 candidates) of a sphere target beside a box fixture."""
    import trimesh
    import yaml

    scene = trimesh.Scene()
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.3)
    scene.add_geometry(sphere.apply_translation([0, 0, 0.5]), geom_name="Target1", node_name="Target1")
    box = trimesh.creation.box((0.4, 0.4, 0.8)).apply_translation([0.8, 0, 0.4])
    scene.add_geometry(box, geom_name="Fixture", node_name="Fixture")
    scene.export(folder / f"part{subdivisions}.glb")
    optics = {"focal_length": 0.012, "aperture": 0.003, "image_distance": 0.01207, "image_min_dim": 0.0048,
              "blur_circle": 1e-5, "pixel_size": 1e-5, "min_edge_pixels": 2}
    data = {"name": f"part{subdivisions}", "seed": 1, "scene": {"file": f"part{subdivisions}.glb"},
            "utility": {"mode": "coverage"},
            "cameras": [{"id": "cam", "count": 4, "range_of_motion": {"min": [-2, -2, 0.2], "max": [2, 2, 2.2]},
                         "voxel_size": 0.8, "body_radius": 0.05, "optics": optics}]}
    path = folder / f"part{subdivisions}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def bench_large(name: str, scenario: Path) -> None:
    from scene.self_occlusion import SelfOcclusion

    started = time.perf_counter()
    problem = build_problem(load_scenario(scenario))
    built = time.perf_counter() - started
    targets, candidates = problem.scene.targets, problem.models[0].candidates
    setup, _ = timed(lambda: SelfOcclusion(problem.scene), repeat=1)
    camera_index = np.repeat(np.arange(len(candidates)), targets.n_vertices)
    vertex_ids = np.tile(np.arange(targets.n_vertices), len(candidates))
    # once untimed on two candidates: numba loads its compiled kernels at a process's first call (~0.15 s
    # once, not throughput); both timings then use the problem's occluder, built with the scene
    problem.features_at(problem.models[0], candidates[:2])
    repeat = 3 if targets.n_faces < 500_000 else 1  # best of 3 on a shared machine, where it is cheap
    engine, _ = timed(lambda: problem.occluder.occluded(candidates, camera_index, vertex_ids), repeat)
    table_s, table = timed(lambda: problem.features_at(problem.models[0], candidates), repeat)
    pairs = len(candidates) * targets.n_faces
    with tempfile.TemporaryDirectory() as folder:
        npz = Path(folder) / "features.npz"
        theta = problem.scenario.utility.orientation_threshold_deg
        write_s, rows = timed(lambda: write_feature_table(npz, table, targets, theta), repeat=1)
        npz_mb = npz.stat().st_size / 1e6
    print(f"{name}: {targets.n_faces:,} facets, {targets.n_vertices:,} vertices, {len(candidates)} candidates; "
          f"scene and candidates {built:.2f} s; self-occlusion set-up {setup:.3f} s (goal < 0.5 s at 42k vertices)")
    print(f"  visibility engine alone {engine:.2f} s ({len(vertex_ids) / engine / 1e6:.1f} M segments/s); whole table "
          f"{table_s:.2f} s = {table_s / engine:.2f}x the engine (goal <= 3x), "
          f"{pairs / table_s / 1e6:.1f} M candidate-facet pairs/s (goal >= 30 M)")
    print(f"  vantage features --out .npz: {rows:,} rows in {write_s:.2f} s ({npz_mb:.0f} MB); "
          f"peak RSS so far: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


def scene_server_ready_s(scenario: Path) -> float:
    """Seconds from spawning ``vantage scene-server --no-cache`` on a fresh router to its READY line."""
    from launch.process import ChildProcess, start_bus, vantage_command

    bus, endpoint = start_bus()
    try:
        started = time.perf_counter()
        server = ChildProcess(vantage_command("scene-server", str(scenario), "--connect", endpoint, "--session",
                                              "bench", "--no-cache"), "scene-server")
        try:
            server.wait_ready(600)
            return time.perf_counter() - started
        finally:
            server.stop()
    finally:
        bus.stop()


def main_large() -> None:
    with tempfile.TemporaryDirectory() as folder:
        scenarios = {name: large_part(Path(folder), subdivisions) for name, subdivisions in LARGE.items()}
        for name, scenario in scenarios.items():
            bench_large(name, scenario)
        print(f"scene server READY on the 82k-facet part: {scene_server_ready_s(scenarios['82k facets']):.1f} s")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", type=Path, default=ROOT / "scenarios" / "multi_target_2cams.yaml")
    parser.add_argument("--largest", type=Path, default=ROOT / "scenarios" / "cell_16cams.yaml")
    arguments = parser.parse_args()
    main(arguments.scenario, arguments.largest)
    main_large()
