"""Chaos benchmark: seeded random fault mixes on bundled scenarios, against their fault-free runs.

    .venv/bin/python bench/chaos.py [--runs 50] [--seed 0] [SCENARIO ...]

Each run is a real ``vantage run`` in coverage mode with a random mix of: message loss, duplication and
delay; a SIGKILL of one agent (at a round or after some seconds); a SIGSTOP pause of one agent for 2-20 s;
a partition (one agent's link to the router cut for 10 s, the ``partition`` fault); CPU starvation (two
busy processes beside the run); a scene-server restart; or a SIGKILL of the launcher itself. Prints, per
run and in total: hangs (a run that does not end with exit 0 or 3 within its timeout: must be 0), runs
reported converged with a violated invariant (0), crashed survivors (an agent that was not killed but
failed: 0), final conflicts (0), processes left behind once the run is over (0; for a killed launcher,
3 x liveness_timeout_s after it), and the ratio of the coverage reached to the fault-free run's (with a
kill, to the fault-free coverage of the survivors): goal >= 0.98 wherever no agent died.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from launch.process import LAUNCHER_PID, vantage_command  # noqa: E402
from launch.run import run  # noqa: E402
from protocol.exits import EXIT_TERMINATED  # noqa: E402
from protocol.transport import exit_on_sigterm  # noqa: E402
from scene.conflict import conflict  # noqa: E402
from scene.scenario import load_scenario  # noqa: E402

DEFAULT_SCENARIOS = ["cube_two_cameras", "multi_target_2cams", "multi_target_3cams", "single_target_3cams", "dxf_cell"]
TIMEOUT_S = 60.0


def fault_mix(rng: np.random.Generator, camera_ids: list[str]) -> tuple[list[dict], dict]:
    """(the scenario's faults, what the bench does beside the run: ``burners``, ``kill_launcher_s``)."""
    faults = [{"kind": "drop", "p": round(float(rng.uniform(0, 0.1)), 3)},
              {"kind": "duplicate", "p": round(float(rng.uniform(0, 0.1)), 3)},
              {"kind": "delay", "ms": [0, round(float(rng.uniform(0, 100)), 1)]}]
    victims = iter(rng.permutation(camera_ids).tolist())
    if len(camera_ids) > 2 and rng.random() < 0.4:
        faults.append({"kind": "kill", "agent": next(victims), **_trigger(rng)})
    if rng.random() < 0.3:
        faults.append({"kind": "pause", "agent": next(victims), **_trigger(rng),
                       "seconds": round(float(rng.uniform(2, 20)), 1)})
    if rng.random() < 0.3:
        faults.append({"kind": "partition", "agent": next(victims, camera_ids[0]), **_trigger(rng), "seconds": 10.0})
    if rng.random() < 0.2:
        faults.append({"kind": "restart-scene-server", "round": int(rng.integers(0, 3))})
    beside = {"burners": 2 if rng.random() < 0.3 else 0}
    # a stopped child cannot act on its parent's death: a killed launcher only in runs without a pause
    if rng.random() < 0.1 and not any(f["kind"] == "pause" for f in faults):
        beside["kill_launcher_s"] = round(float(rng.uniform(2, 6)), 1)
    return faults, beside


def _trigger(rng: np.random.Generator) -> dict:
    return {"round": int(rng.integers(1, 4))} if rng.random() < 0.5 else {"after_s": round(float(rng.uniform(0, 1)), 2)}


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


def one_run(name: str, faults: list[dict], beside: dict, clean: dict[int, float], folder: Path) -> dict:
    scenario_path = _scenario_file(name, faults, folder)
    scenario = load_scenario(scenario_path)
    with Burners(beside["burners"]):
        if "kill_launcher_s" in beside:
            return _killed_launcher(scenario_path, beside["kill_launcher_s"], scenario, folder)
        started = time.monotonic()
        code = run(str(scenario_path), out=str(folder / "out"), mode="coverage", casebase=str(folder / "casebase"))
        wall = time.monotonic() - started
    result = json.loads((folder / "out" / "result.json").read_text())
    killed = {f["agent"] for f in faults if f["kind"] == "kill"}
    failed = {a["id"] for a in result["agents"] if a["status"] == "failed"}
    survivors = len(result["agents"]) - len(failed & killed)
    ratio = result["coverage"]["all"] / clean[survivors] if clean[survivors] > 0 else 1.0
    return {"code": code, "wall_s": wall, "hang": code not in (0, 3) or wall > TIMEOUT_S + 60,
            "false_success": result["converged"] and not result["invariants"]["ok"],
            "crashed": len(failed - killed), "conflicts": _conflicts(result, scenario), "left": len(_left_by(os.getpid(), folder)),
            "ratio": ratio, "someone_died": bool(killed)}


def _killed_launcher(scenario_path: Path, after_s: float, scenario, folder: Path) -> dict:
    """SIGKILL a ``vantage run`` after ``after_s``; count what is left 3 x liveness_timeout_s later."""
    command = vantage_command("run", str(scenario_path), "--out", str(folder / "out"), "--mode", "coverage")
    started = time.monotonic()
    launcher = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        time.sleep(after_s)
        launcher.kill()
        launcher.wait(10)
        deadline = time.monotonic() + 3 * scenario.spec.negotiation.liveness_timeout_s
        while _left_by(launcher.pid, folder) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = len(_left_by(launcher.pid, folder))
    finally:
        for process in _left_by(launcher.pid, folder):  # whatever outlived it is not left for the next run
            process.kill()
    return {"code": -9, "wall_s": time.monotonic() - started, "hang": False, "false_success": False, "crashed": 0,
            "conflicts": 0, "left": left, "ratio": float("nan"), "someone_died": True}


def _left_by(launcher_pid: int, folder: Path) -> list[psutil.Process]:
    """Processes a launcher started that still run: exec'd ones say so by their ``VANTAGE_LAUNCHER_PID``,
    agents forked from the agent template by the run's scenario file (in ``folder``) on their command line."""
    found = []
    for process in psutil.process_iter():
        try:
            ours = (process.environ().get(LAUNCHER_PID) == str(launcher_pid)
                    or f"{folder}{os.sep}" in " ".join(process.cmdline()))
            if ours and process.status() != psutil.STATUS_ZOMBIE:
                found.append(process)
        except psutil.Error:
            continue
    return found


class Burners:
    """``count`` busy processes beside the run (CPU starvation), stopped at the end of the ``with``."""

    def __init__(self, count: int):
        self.count, self.processes = count, []

    def __enter__(self) -> "Burners":
        self.processes = [subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)
                          for _ in range(self.count)]
        return self

    def __exit__(self, *exc) -> None:
        for process in self.processes:
            process.kill()
            process.wait(10)


def clean_coverage(name: str, agents: int, folder: Path) -> float:
    """Coverage of the fault-free run of the scenario's first ``agents`` cameras."""
    assert run(str(ROOT / "scenarios" / f"{name}.yaml"), agents=agents, out=str(folder / f"clean-{agents}"),
               mode="coverage", casebase=str(folder / f"clean-cb-{agents}")) == 0
    return json.loads((folder / f"clean-{agents}" / "result.json").read_text())["coverage"]["all"]


def main(names: list[str], runs: int, seed: int, keep: Path | None = None) -> int:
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
        print(f"{'run':>4} {'scenario':<20} {'exit':>4} {'wall s':>6} {'crashed':>7} {'conflicts':>9} {'left':>4} "
              f"{'ratio':>6}  faults")
        for index in range(runs):
            name = names[index % len(names)]
            ids = [c.id for c in load_scenario(ROOT / "scenarios" / f"{name}.yaml").cameras]
            faults, beside = fault_mix(rng, ids)
            run_folder = folder / f"run-{index}"
            run_folder.mkdir()
            row = one_run(name, faults, beside, clean[name], run_folder)
            if keep is not None and _failed(row) and (run_folder / "out").is_dir():
                shutil.copytree(run_folder / "out", keep / f"run-{index}", dirs_exist_ok=True)
            rows.append(row)
            print(f"{index:>4} {name:<20} {row['code']:>4} {row['wall_s']:>6.1f} {row['crashed']:>7} "
                  f"{row['conflicts']:>9} {row['left']:>4} {row['ratio']:>6.3f}  "
                  f"{json.dumps(faults + [beside], separators=(',', ':'))}", flush=True)
    return summary(rows)


def summary(rows: list[dict]) -> int:
    hangs = sum(r["hang"] for r in rows)
    ratios = [r["ratio"] for r in rows if not r["someone_died"]]
    print(f"\nruns {len(rows)}  hangs {hangs}  converged with a violated invariant "
          f"{sum(r['false_success'] for r in rows)}  crashed survivors {sum(r['crashed'] for r in rows)}  "
          f"final conflicts {sum(r['conflicts'] for r in rows)}  processes left {sum(r['left'] for r in rows)}")
    print(f"coverage ratio to fault-free where no agent died ({len(ratios)} runs): "
          f"mean {np.mean(ratios):.3f}, min {min(ratios, default=float('nan')):.3f}, "
          f"below 0.98: {sum(r < 0.98 for r in ratios)}")
    return 1 if hangs or any(_failed(r) for r in rows) else 0


def _failed(row: dict) -> bool:
    """A run that misses a goal of the benchmark (a run where an agent died may cover less)."""
    below = not row["someone_died"] and row["ratio"] < 0.98
    return bool(row["hang"] or row["crashed"] or row["conflicts"] or row["false_success"] or row["left"] or below)


if __name__ == "__main__":
    exit_on_sigterm(EXIT_TERMINATED)  # a SIGTERM unwinds through the finally blocks that stop every child
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=DEFAULT_SCENARIOS)
    parser.add_argument("--runs", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", type=Path, help="copy the out/ folder (result, trace, logs) of each failed run here")
    arguments = parser.parse_args()
    sys.exit(main(arguments.scenarios, arguments.runs, arguments.seed, arguments.keep))
