"""Visibility benchmark: segment tests per second over a bundled scenario's full candidate set.

    .venv/bin/python bench/visibility.py [SCENARIO]

Compared in the same run against (a) trimesh's ``mesh.ray.intersects_any``
called once per candidate (unbounded rays: a different, wrong question, but
the obvious way to write it) and (b) one plain single-threaded embreex
``OCCLUDED`` call over all segments without incident-triangle handling.
Also times the whole feature table of the largest bundled scenario and
prints the peak RSS and the projected size of a 10,000 x 2 x 5,000 table.
"""
from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from embreex import mesh_construction, rtcore_scene  # noqa: E402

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


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", type=Path, default=ROOT / "scenarios" / "multi_target_2cams.yaml")
    parser.add_argument("--largest", type=Path, default=ROOT / "scenarios" / "cell_16cams.yaml")
    arguments = parser.parse_args()
    main(arguments.scenario, arguments.largest)
