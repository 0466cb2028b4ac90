"""The simulator against real processes, and plant floors past what one machine runs as processes.

    .venv/bin/python bench/simulate.py [--plants 16 64 256 1024] [--real 16 256] [--time-limit 1800] [--protocol local|global]

For each plant size N (scenarios/generate.py's plant floor: 2 x 2 cells of 4 cameras for 16, 4 x 4
for 64, 8 x 8 for 256, 16 x 16 for 1,024; the feature tables computed once into a cache of this
invocation, which both the real run and the simulation read, by ``vantage greedy``, whose coverage
is the ``greedy`` column), ``vantage simulate`` runs in a process of its own, and for the sizes in
``--real`` a real ``vantage run`` beside it. Printed per row: wall time from the command's start to
its result.json, peak RSS, rounds, negotiation messages per camera (sent, by the trace, PINGs and
their ACKs aside), coverage and its certified gap, and ``deliv.`` the largest share, over the cameras,
of the goal of deliveries a round (a camera's messages received / rounds over 2 x its degree + 2:
<= 1 meets it); for the real run the same, side by side, with the seconds from the end of the
negotiation to result.json (``after s``), the liveness share of all its messages, the messages its
cameras set aside as not their neighbours' (``ignored``), the largest and median PSS of an agent
process while the whole team is alive (sampled every second: see AgentPss), whether rounds, messages by type and placement equal the simulation's
(``same``) and the ratio simulated / real wall time (the goal: <= 0.2). ``core KiB/cam`` is the
simulator's memory beyond the feature tables, per camera: the peak RSS of the simulation less the
RSS once the tables are loaded, over N (goal <= 1024).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from protocol.exits import EXIT_TERMINATED  # noqa: E402
from protocol.transport import exit_on_sigterm  # noqa: E402

SHAPES = {16: (2, 2, 0.7), 64: (4, 4, 0.7), 256: (8, 8, 1.0), 1024: (16, 16, 1.0)}
"""Cameras -> (rows, cols) of cells of 4 cameras, and the voxel size (coarser for 256: today's protocol
has every camera evaluate its whole table every round, and at 0.7 m 256 cameras took > 25 min)."""


def make_plant(folder: Path, cameras: int, protocol: str) -> Path:
    """The plant scenario of ``cameras`` cameras in ``folder`` (the bundled one for 16), negotiated by
    ``protocol``."""
    import yaml

    folder.mkdir(parents=True, exist_ok=True)
    if cameras == 16:
        source = ROOT / "scenarios" / "plant_16.yaml"
    else:
        sys.path.insert(0, str(ROOT / "scenarios"))
        from generate import write_plant

        (folder / "scenes").mkdir(parents=True, exist_ok=True)
        rows, cols, voxel = SHAPES[cameras]
        source = folder / f"{write_plant(folder, folder / 'scenes', rows, cols, voxel=voxel)}.yaml"
    data = yaml.safe_load(source.read_text())
    data["scene"]["file"] = str((source.parent / data["scene"]["file"]).resolve())
    data["negotiation"] = {**data.get("negotiation", {}), "protocol": protocol}
    path = folder / f"{source.stem}-{protocol}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def measure_simulation(scenario: Path) -> dict:
    """In this process (run as ``--one``): tables, then the simulation; what bench rows need."""
    from launch.negotiation import build_result
    from launch.simulation import Latency, simulate
    from scene.problem import build_problem
    from scene.scenario import load_scenario

    started = time.perf_counter()
    problem = build_problem(load_scenario(scenario))
    problem.agents_tables(None)
    tables_rss = _rss_kib()
    finals, messages, virtual_s = simulate(problem, Latency(), 0.0, problem.scenario.seed)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    wall_s = time.perf_counter() - started
    result = build_result(problem, problem.scenario, {c.id: None for c in problem.scenario.cameras}, finals,
                          messages, True, virtual_s)
    return {"wall_s": wall_s, "peak_mib": peak / 1024, "core_kib_per_camera": max(peak - tables_rss, 0) / len(finals),
            "virtual_s": virtual_s, "by_type": _negotiation_by_type(messages),
            "final": sum(1 for f in finals.values() if f and f["status"] == "final"), **_figures(result)}


def _figures(result: dict) -> dict:
    """What a row shows of a result.json, the simulation's or the real run's."""
    rounds = max(result["rounds"], 1)
    deliveries = [a.get("messages_received", 0) / rounds / (2 * a["neighbours"] + 2) for a in result["agents"]]
    return {"rounds": result["rounds"], "cameras": len(result["agents"]), "coverage": result["coverage"]["all"],
            "gap": result.get("gap"), "deliveries": max(deliveries, default=0.0),
            "placement": sorted([a["id"], a.get("position"), a.get("target")] for a in result["agents"])}


def _negotiation_by_type(messages: list[dict]) -> dict[str, int]:
    """Messages by type less the PINGs and the ACKs answering them (a loaded machine's, not the protocol's)."""
    from protocol.trace import counts, negotiation_messages

    return dict(sorted(counts(negotiation_messages(messages))[0].items()))


def _rss_kib() -> float:
    with open("/proc/self/status") as status:
        return float(next(line for line in status if line.startswith("VmRSS")).split()[1])


def simulated(scenario: Path, time_limit: float, env: dict) -> dict | None:
    """``measure_simulation`` in a process of its own (its peak RSS is the simulation's alone)."""
    command = [sys.executable, __file__, "--one", str(scenario)]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=time_limit, env=env, check=True)
    except subprocess.TimeoutExpired:
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])


def real(scenario: Path, out: Path, env: dict, cameras: int) -> dict:
    """A real ``vantage run``: wall time to its result.json, the run's figures, the agents' PSS."""
    started = time.perf_counter()
    stderr = out.parent / f"{out.name}.stderr"
    with stderr.open("w") as errors:
        launcher = subprocess.Popen([sys.executable, str(ROOT / "launcher.py"), "run", str(scenario), "--out", str(out)],
                                    stdout=subprocess.DEVNULL, stderr=errors, env=env)
        pss = AgentPss(launcher.pid, cameras)
        code = launcher.wait()
    wall = time.perf_counter() - started
    agents_pss = pss.stop()
    if not (out / "result.json").is_file():  # what the launcher said, not a traceback of this bench's
        last = stderr.read_text().strip().splitlines()[-1:] or ["(nothing on stderr)"]
        raise SystemExit(f"bench/simulate.py: the real run of {scenario.name} exited {code} without a result: {last[0]}")
    result = json.loads((out / "result.json").read_text())
    trace = [json.loads(line) for line in (out / "trace.jsonl").read_text().splitlines()]
    return {"wall_s": wall, "messages": result["messages"]["total"], "by_type": _negotiation_by_type(trace),
            "final": sum(a["status"] == "final" for a in result["agents"]), "liveness": result["messages"]["liveness"],
            "ignored": result["messages"]["ignored"], "pss_mb": agents_pss,
            "after_s": wall - result["start_time_s"] - result["negotiation_time_s"], **_figures(result)}


class AgentPss:
    """The peak PSS of every agent process under ``root`` while all ``team`` of them live, sampled every
    ``every_s`` until stopped. PSS splits each page among the processes that share it: the agents share
    the pages of the template they were forked from, so with fewer of them alive (starting, or leaving
    after TERM) each one's share is larger. At the 256-camera plant that was 35-38 MB an agent with all
    of them alive and 50 MB for the last one left."""

    def __init__(self, root: int, team: int, every_s: float = 1.0):
        self.root, self.team, self.peak = root, team, {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, args=(every_s,), daemon=True)
        self._thread.start()

    def _sample(self, every_s: float) -> None:
        while not self._stop.wait(every_s):
            try:
                children = psutil.Process(self.root).children(recursive=True)
            except psutil.Error:
                return
            agents = []
            for child in children:
                try:
                    if " agent " in " ".join(child.cmdline()):
                        agents.append((child.pid, _pss_bytes(child.pid)))
                except (psutil.Error, OSError):
                    continue
            if len(agents) >= self.team:
                for pid, pss in agents:
                    self.peak[pid] = max(self.peak.get(pid, 0), pss)

    def stop(self) -> tuple[float, float]:
        """(largest, median) peak PSS of an agent, MB."""
        self._stop.set()
        self._thread.join()
        values = sorted(self.peak.values()) or [0]
        return values[-1] / 1e6, values[len(values) // 2] / 1e6


def _pss_bytes(pid: int) -> int:
    with open(f"/proc/{pid}/smaps_rollup") as rollup:
        return 1024 * int(next(line for line in rollup if line.startswith("Pss:")).split()[1])


def warm_tables(scenario: Path, env: dict, out: Path) -> tuple[float, float]:
    """Compute the plant's feature tables into the cache once, by ``vantage greedy``: (seconds taken,
    the greedy coverage)."""
    started = time.perf_counter()
    subprocess.run([sys.executable, str(ROOT / "launcher.py"), "greedy", str(scenario), "--out", str(out)],
                   capture_output=True, env=env, check=True)
    return time.perf_counter() - started, json.loads(out.read_text())["coverage"]["all"]


def main(plants: list[int], reals: list[int], time_limit: float, protocol: str) -> None:
    with tempfile.TemporaryDirectory(prefix="vantage-bench-simulate-") as folder:
        folder = Path(folder)
        from launch.process import ONE_THREAD

        # the simulation's process as vantage simulate sets it up: one BLAS thread
        env = {**os.environ, **ONE_THREAD, "VANTAGE_CACHE": str(folder / "cache")}
        print(f"{'cameras':>7} {'tables s':>8} {'greedy':>6} | {'sim wall s':>10} {'peak MiB':>8} {'core KiB/cam':>12} "
              f"{'rounds':>6} {'msg/cam':>7} {'cover':>6} {'gap':>6} {'deliv.':>6} | {'real wall s':>11} {'after s':>7} "
              f"{'rounds':>6} {'msg/cam':>7} {'live %':>6} {'ignored':>7} {'PSS MB':>9} {'cover':>6} {'deliv.':>6} "
              f"{'same':>5} {'sim/real':>8}")
        for cameras in plants:
            scenario = make_plant(folder / f"plant-{cameras}", cameras, protocol)
            tables_s, greedy = warm_tables(scenario, env, folder / f"greedy-{cameras}.json")
            sim = simulated(scenario, time_limit, env)
            line = f"{cameras:>7} {tables_s:>8.1f} {greedy:>6.1%} | "
            if sim is None:
                line += f"{'> ' + str(int(time_limit)):>10} {'-':>8} {'-':>12} {'-':>6} {'-':>7} {'-':>6} {'-':>6} {'-':>6} | "
            else:
                line += (f"{sim['wall_s']:>10.1f} {sim['peak_mib']:>8.0f} {sim['core_kib_per_camera']:>12.0f} "
                         f"{sim['rounds']:>6} {sum(sim['by_type'].values()) / cameras:>7.1f} {sim['coverage']:>6.1%} "
                         f"{sim['gap']:>6.2%} {sim['deliveries']:>6.2f} | ")
            if cameras in reals:
                got = real(scenario, folder / f"real-{cameras}", env, cameras)
                same = sim is not None and all(sim[k] == got[k] for k in ("rounds", "by_type", "placement"))
                ratio = f"{sim['wall_s'] / got['wall_s']:.2f}" if sim is not None else "-"
                line += (f"{got['wall_s']:>11.1f} {got['after_s']:>7.1f} {got['rounds']:>6} "
                         f"{sum(got['by_type'].values()) / cameras:>7.1f} {100 * got['liveness'] / got['messages']:>6.1f} "
                         f"{got['ignored']:>7} {got['pss_mb'][0]:>4.0f}/{got['pss_mb'][1]:<4.0f} {got['coverage']:>6.1%} "
                         f"{got['deliveries']:>6.2f} {str(same):>5} {ratio:>8}")
            print(line, flush=True)


if __name__ == "__main__":
    exit_on_sigterm(EXIT_TERMINATED)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", type=int, nargs="+", default=[16, 64, 256], choices=sorted(SHAPES))
    parser.add_argument("--real", type=int, nargs="*", default=[16], help="sizes also run as real processes")
    parser.add_argument("--time-limit", type=float, default=1800.0, help="seconds a simulation may take")
    parser.add_argument("--protocol", choices=["local", "global"], default="local",
                        help="negotiation.protocol of the plants (the issue 28 baseline is global)")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(measure_simulation(Path(args.one))))
    else:
        main(args.plants, args.real, args.time_limit, args.protocol)
