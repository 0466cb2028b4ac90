"""Feature tables of plant floors: the full table against the coverage table (scene/coverage_table.py).

    .venv/bin/python bench/tables.py [--plants 16 64 256] [--no-full 1024]

For each plant (bench/simulate.py's shapes; ``--no-full`` sizes get the coverage table only: their full
tables take minutes), each in a process of its own and without the table cache: the seconds to compute
every camera entry's full table (every (candidate, target) action against every target vertex, edge
and facet) and its coverage table (the inspected facets only, on what each group of candidates can
reach), the bytes each holds (the full table's six packed bit arrays and counts; the coverage table's
compressed rows), the peak RSS of each process, and the ratios full / coverage. Goals (issue 29 item 2):
a 256-camera plant's tables <= 30 s and <= 2 GB; a plant 4x larger <= 4.5x the time.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from simulate import SHAPES, make_plant  # noqa: E402


def measure(scenario: Path, kind: str) -> dict:
    """In this process (run as ``--one``): every entry's table of ``kind`` (full or coverage)."""
    from scene.problem import build_problem
    from scene.scenario import load_scenario

    problem = build_problem(load_scenario(scenario))
    started, nbytes = time.perf_counter(), 0
    for entry in problem.models:
        nbytes += (problem.features(entry) if kind == "full" else problem.inspected_rows(entry)).nbytes
    return {"seconds": time.perf_counter() - started, "bytes": nbytes,
            "rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def _in_process(scenario: Path, kind: str) -> dict:
    env = {**os.environ, "VANTAGE_NO_CACHE": "1"}
    done = subprocess.run([sys.executable, __file__, "--one", str(scenario), kind], capture_output=True, text=True,
                          env=env, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=int, nargs="+", default=[16, 64, 256], choices=sorted(SHAPES))
    parser.add_argument("--no-full", type=int, nargs="*", default=[], choices=sorted(SHAPES))
    parser.add_argument("--one", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure(Path(args.one[0]), args.one[1])))
        return 0
    print("cameras | full s  full MiB  RSS MiB | coverage s  coverage MiB  RSS MiB | time x  size x")
    with tempfile.TemporaryDirectory() as folder:
        for cameras in sorted(set(args.plants) | set(args.no_full)):
            scenario = make_plant(Path(folder) / str(cameras), cameras, "local")
            cover = _in_process(scenario, "coverage")
            full = None if cameras in args.no_full else _in_process(scenario, "full")
            left = ("      -         -        - " if full is None else
                    f"{full['seconds']:7.1f} {full['bytes'] / 2**20:9.1f} {full['rss_mib']:8.0f} ")
            ratios = "" if full is None else (f"{full['seconds'] / cover['seconds']:7.1f} "
                                              f"{full['bytes'] / max(cover['bytes'], 1):7.1f}")
            print(f"{cameras:7d} | {left}| {cover['seconds']:10.1f} {cover['bytes'] / 2**20:12.1f} "
                  f"{cover['rss_mib']:8.0f} | {ratios}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
