"""Case-based learning (thesis 5.4): messages per agent and final coverage on the learning scene with no
learning, an exact repeat, the scene translated by (0.8, 0.6, 0) and rotated 30 deg about z, and the
same targets among changed occluders (learning_changed: the crate moved 1.3 m, a bin and a wall added).

    .venv/bin/python bench/learning.py [--mode thesis|coverage]
    .venv/bin/python bench/learning.py --plant 64    # a plant floor fresh, then twice again from its cases

Every learned run starts from a case base filled by one run of the original scene; every comparison is
against the same scene negotiated without learning, measured in the same invocation.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from launch.benchmark import learning_markdown, learning_rows, repeat_markdown, repeat_rows  # noqa: E402
from protocol.exits import EXIT_TERMINATED  # noqa: E402
from protocol.transport import exit_on_sigterm  # noqa: E402

if __name__ == "__main__":
    exit_on_sigterm(EXIT_TERMINATED)  # a SIGTERM unwinds through the finally blocks that stop every child
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mode", choices=("thesis", "coverage"), default="thesis")
    parser.add_argument("--plant", type=int, choices=(16, 64, 256),
                        help="instead: a plant of this many cameras (local protocol) run three times into one folder")
    args = parser.parse_args()
    if args.plant:
        import tempfile

        from simulate import make_plant

        with tempfile.TemporaryDirectory() as folder:
            print(repeat_markdown(repeat_rows(make_plant(Path(folder), args.plant, "local"), runs=3)), end="")
    else:
        print(learning_markdown(args.mode, learning_rows(args.mode)), end="")
