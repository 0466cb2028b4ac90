"""Chaos benchmark: seeded random fault mixes on bundled scenarios, against their fault-free runs.

    .venv/bin/python bench/chaos.py [--runs 50] [--seed 0] [SCENARIO ...]

Each run is a real ``vantage run`` in coverage mode with a random mix of message loss, duplication and
delay, a SIGKILL of one agent (at a round or after some seconds) and a scene-server restart. Prints, per
run and in total: hangs (a run that does not end with exit 0 or 3 within its timeout: must be 0), crashed
survivors (an agent that was not killed but failed: 0), final conflicts (0), and the mean ratio of the
coverage reached to the fault-free run's (with a kill, to the fault-free coverage of the survivors).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from launch.run import run  # noqa: E402
from protocol.transport import exit_on_sigterm  # noqa: E402
from scene.conflict import conflict  # noqa: E402
from scene.scenario import load_scenario  # noqa: E402

DEFAULT_SCENARIOS = ["cube_two_cameras", "multi_target_2cams", "multi_target_3cams", "single_target_3cams", "dxf_cell"]
TIMEOUT_S = 60.0


def fault_mix(rng: np.random.Generator, camera_ids: list[str]) -> list[dict]:
    faults = [{"kind": "drop", "p": round(float(rng.uniform(0, 0.1)), 3)},
              {"kind": "duplicate", "p": round(float(rng.uniform(0, 0.1)), 3)},
              {"kind": "delay", "ms": [0, round(float(rng.uniform(0, 100)), 1)]}]
    if len(camera_ids) > 2 and rng.random() < 0.5:
        victim = str(rng.choice(camera_ids))
        trigger = {"round": int(rng.integers(1, 4))} if rng.random() < 0.5 else {"after_s": round(float(rng.uniform(0, 1)), 2)}
        faults.append({"kind": "kill", "agent": victim, **trigger})
    if rng.random() < 0.3:
        faults.append({"kind": "restart-scene-server", "round": int(rng.integers(0, 3))})
    return faults


def _scenario_file(name: str, faults: list[dict], folder: Path) -> Path:
    data = yaml.safe_load((ROOT / "scenarios" / f"{name}.yaml").read_text())
    data["scene"]["file"] = str(ROOT / "scenarios" / data["scene"]["file"])
    data["faults"] = faults
    data.setdefault("negotiation", {})["timeout_s"] = TIMEOUT_S
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _conflicts(result: dict, scenario) -> int:
    cameras = {c.id: c for c in scenario.cameras}
    finals = [a for a in result["agents"] if a["status"] == "final"]
    return sum(conflict(a["position"], b["position"], cameras[a["id"]].body_radius, cameras[b["id"]].body_radius,
                        scenario.utility.min_separation)
               for i, a in enumerate(finals) for b in finals[i + 1:])


def one_run(name: str, faults: list[dict], clean: dict[int, float], folder: Path) -> dict:
    scenario_path = _scenario_file(name, faults, folder)
    started = time.monotonic()
    code = run(str(scenario_path), out=str(folder / "out"), mode="coverage", casebase=str(folder / "casebase"))
    wall = time.monotonic() - started
    result = json.loads((folder / "out" / "result.json").read_text())
    killed = {f["agent"] for f in faults if f["kind"] == "kill"}
    failed = {a["id"] for a in result["agents"] if a["status"] == "failed"}
    survivors = len(result["agents"]) - len(failed & killed)
    return {"code": code, "wall_s": wall, "hang": code not in (0, 3) or wall > TIMEOUT_S + 60,
            "crashed": len(failed - killed), "conflicts": _conflicts(result, load_scenario(scenario_path)),
            "ratio": result["coverage"]["all"] / clean[survivors] if clean[survivors] > 0 else 1.0}


def clean_coverage(name: str, agents: int, folder: Path) -> float:
    """Coverage of the fault-free run of the scenario's first ``agents`` cameras."""
    assert run(str(ROOT / "scenarios" / f"{name}.yaml"), agents=agents, out=str(folder / f"clean-{agents}"),
               mode="coverage", casebase=str(folder / f"clean-cb-{agents}")) == 0
    return json.loads((folder / f"clean-{agents}" / "result.json").read_text())["coverage"]["all"]


def main(names: list[str], runs: int, seed: int) -> int:
    rng = np.random.default_rng(seed)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        clean = {}
        for name in names:
            n = len(load_scenario(ROOT / "scenarios" / f"{name}.yaml").cameras)
            clean[name] = {n: clean_coverage(name, n, folder)}
            if n > 2:
                clean[name][n - 1] = clean_coverage(name, n - 1, folder)
        print(f"{'run':>4} {'scenario':<20} {'exit':>4} {'wall s':>6} {'crashed':>7} {'conflicts':>9} {'ratio':>6}  faults")
        for index in range(runs):
            name = names[index % len(names)]
            ids = [c.id for c in load_scenario(ROOT / "scenarios" / f"{name}.yaml").cameras]
            faults = fault_mix(rng, ids)
            run_folder = folder / f"run-{index}"
            run_folder.mkdir()
            row = one_run(name, faults, clean[name], run_folder)
            rows.append(row)
            print(f"{index:>4} {name:<20} {row['code']:>4} {row['wall_s']:>6.1f} {row['crashed']:>7} "
                  f"{row['conflicts']:>9} {row['ratio']:>6.3f}  {json.dumps(faults, separators=(',', ':'))}", flush=True)
    hangs = sum(r["hang"] for r in rows)
    print(f"\nruns {len(rows)}  hangs {hangs}  crashed survivors {sum(r['crashed'] for r in rows)}  "
          f"final conflicts {sum(r['conflicts'] for r in rows)}  "
          f"mean coverage ratio to fault-free {np.mean([r['ratio'] for r in rows]):.3f} "
          f"(min {min(r['ratio'] for r in rows):.3f})")
    return 1 if hangs or any(r["crashed"] or r["conflicts"] for r in rows) else 0


if __name__ == "__main__":
    exit_on_sigterm(128 + 15)  # a SIGTERM unwinds through the finally blocks that stop every child
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=DEFAULT_SCENARIOS)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    arguments = parser.parse_args()
    sys.exit(main(arguments.scenarios, arguments.runs, arguments.seed))
