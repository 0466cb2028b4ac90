"""Scaling benchmark: rounds, messages per agent and negotiation time for 2..32 agents.

    .venv/bin/python bench/scale.py [--agents 2 4 8 16 32] [--mode coverage] [SCENARIO]

Each run is a real ``vantage run`` (router, scene server, one process per camera). Messages are the
negotiation's (PINGs and the ACKs answering them are counted apart: their number follows the load of
the machine); the ratio column compares negotiation messages per agent / N with the 2-agent run
measured in the same invocation (1.0 everywhere: linear growth).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from launch.run import run  # noqa: E402
from protocol.transport import exit_on_sigterm  # noqa: E402


def main(scenario: Path, counts: list[int], mode: str) -> None:
    print(f"{'agents':>6} {'exit':>4} {'rounds':>6} {'messages':>9} {'per agent':>10} {'ratio':>6} "
          f"{'liveness':>8} {'negotiation s':>13} {'wall s':>7} {'coverage':>8}")
    baseline = None
    for n in counts:
        with tempfile.TemporaryDirectory() as out:
            started = time.monotonic()
            code = run(str(scenario), agents=n, out=out, mode=mode)
            wall = time.monotonic() - started
            result = json.loads((Path(out) / "result.json").read_text())
        liveness = result["messages"]["liveness"]
        negotiation = result["messages"]["total"] - liveness
        per_agent = negotiation / n
        baseline = baseline or per_agent / n
        print(f"{n:>6} {code:>4} {result['rounds']:>6} {negotiation:>9} {per_agent:>10.1f} "
              f"{per_agent / n / baseline:>6.2f} {liveness:>8} {result['negotiation_time_s']:>13.2f} {wall:>7.1f} "
              f"{result['coverage']['all']:>8.1%}", flush=True)


if __name__ == "__main__":
    exit_on_sigterm(128 + 15)  # a SIGTERM unwinds through the finally blocks that stop every child
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", type=Path, default=ROOT / "scenarios" / "multi_target_3cams.yaml")
    parser.add_argument("--agents", type=int, nargs="+", default=[2, 4, 8, 16, 32])
    parser.add_argument("--mode", choices=("thesis", "coverage"), default="coverage")
    arguments = parser.parse_args()
    main(arguments.scenario, arguments.agents, arguments.mode)
