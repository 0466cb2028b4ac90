"""``vantage bench``: every placement method on bundled scenarios, judged by the same evaluation.

Methods: the exact coverage optimum (MILP), sequential greedy, random feasible placement (mean and
standard deviation over 20 seeds), selfish, and the negotiating agents in thesis and coverage mode, under
both negotiation protocols (local and global).
Writes ``bench.csv`` and ``bench.md`` to the output folder; ``--docs`` also regenerates docs/results.md.
"""
from __future__ import annotations

import csv
import io
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from launch.run import run
from planning.baselines import random_placement, selfish_placement
from planning.instance import greedy_actions, instance_of, placements_of
from scene.evaluation import evaluate, read_placements
from planning.exhaustive import enumerate_pairs, solve_thesis
from planning.optimum import solve_coverage
from scene.output import atomic_write
from scene.problem import build_problem
from scene.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
COLUMNS = ("scenario", "N", "method", "coverage", "ratio_to_optimum", "global_utility", "messages", "wall_s")
RANDOM_SEEDS = 20
PROTOCOLS = ("local", "global")
"""``local``: statuses to neighbours, several movers a round (the default); ``global``: thesis 4.7."""


def _timed(function):
    started = time.perf_counter()
    value = function()
    return value, time.perf_counter() - started


def scenario_rows(path: Path, progress=print) -> list[dict]:
    scenario = load_scenario(path)
    problem = build_problem(scenario)
    for entry in problem.models:
        problem.features(entry)
    n = len(scenario.cameras)
    base = {"scenario": scenario.name, "N": n}
    solution, seconds = _timed(lambda: solve_coverage(instance_of(problem)))
    optimum = solution.share
    rows = []

    def add(method, placements, wall, messages=""):
        report = evaluate(problem, placements)
        cover, value = report["coverage"]["all"], report["global_utility"]
        rows.append(base | {"method": method, "coverage": cover, "ratio_to_optimum": cover / optimum,
                            "global_utility": value, "messages": messages, "wall_s": wall})
        progress(f"{scenario.name}: {method} coverage {cover:.3f} ({cover / optimum:.3f} of optimum)")

    add("optimum (MILP)" + ("" if solution.optimal else f", gap {solution.gap:.3g}"),
        placements_of(problem, solution.actions), seconds)
    placements, seconds = _timed(lambda: placements_of(problem, greedy_actions(instance_of(problem))))
    add("greedy", placements, seconds)
    reports, seconds = _timed(lambda: [evaluate(problem, random_placement(problem, seed)) for seed in range(RANDOM_SEEDS)])
    covers = np.array([r["coverage"]["all"] for r in reports])
    utilities = np.array([r["global_utility"] for r in reports])
    rows.append(base | {"method": f"random x{RANDOM_SEEDS} (sd {covers.std():.3f})", "coverage": float(covers.mean()),
                        "ratio_to_optimum": float(covers.mean()) / optimum, "global_utility": float(utilities.mean()),
                        "messages": "", "wall_s": seconds / RANDOM_SEEDS})
    placements, seconds = _timed(lambda: selfish_placement(problem))
    add("selfish", placements, seconds)
    for mode in ("thesis", "coverage"):
        for protocol in PROTOCOLS:
            with tempfile.TemporaryDirectory() as out:
                code = run(str(path), out=out, mode=mode, protocol=protocol)
                result = json.loads((Path(out) / "result.json").read_text())
                placements = read_placements(Path(out) / "result.json", scenario, problem.scene.targets.names)
            label = f"agents, {mode} mode, {protocol}" + ("" if code == 0 else f" (exit {code})")
            add(label, placements, result["negotiation_time_s"], result["messages"]["total"])
    return rows


def thesis_row(path: Path) -> dict | None:
    """Thesis objective on a 2-camera scenario: branch-and-bound against plain enumeration."""
    problem = build_problem(load_scenario(path))
    cameras = problem.scenario.cameras
    if len(cameras) != 2 or cameras[0].entry != cameras[1].entry:
        return None
    problem.features(0)
    solution = solve_thesis(problem)
    best, plain_s = enumerate_pairs(problem)
    return {"scenario": problem.scenario.name, "optimum": solution.value, "bnb_s": solution.seconds,
            "scored": solution.evaluated, "pairs": solution.enumeration, "plain_s": plain_s,
            "agree": abs(best - solution.value) < 1e-3}


def thesis_markdown(rows: list[dict]) -> str:
    return table(["scenario", "thesis optimum", "B&B s", "pairs scored", "all pairs", "plain enumeration s",
                  "speed-up", "agree"],
                 [[r["scenario"], f"{r['optimum']:.2f}", f"{r['bnb_s']:.3f}", f"{r['scored']:,}", f"{r['pairs']:,}",
                   f"{r['plain_s']:.2f}", f"{r['plain_s'] / r['bnb_s']:.2g}x", r["agree"]] for r in rows])


LEARNING_VARIANTS = {"exact repeat": "learning", "translated (0.8, 0.6, 0)": "learning_translated",
                     "rotated 30 deg about z": "learning_rotated",
                     "same targets, changed occluders": "learning_changed"}
"""Goals (issue 18): >= 60% fewer negotiation messages for the repeat, >= 50% moved, >= 40% changed."""


def _negotiate(name: str, out: Path, casebase: Path, mode: str) -> dict:
    code = run(str(SCENARIOS / f"{name}.yaml"), out=str(out), casebase=str(casebase), mode=mode)
    result = json.loads((out / "result.json").read_text())
    return result | {"exit": code}


def _learning_row(case: str, result: dict, fresh: dict | None) -> dict:
    messages = result["messages"]["total"]
    return {"case": case, "messages": messages, "coverage": result["coverage"]["all"],
            "per_agent": " ".join(f"{a['id']}:{sum(a['messages_sent'].values())}" for a in result["agents"]),
            "fewer": None if fresh is None else 1 - messages / fresh["messages"]["total"],
            "coverage_without": None if fresh is None else fresh["coverage"]["all"]}


def learning_rows(mode: str) -> list[dict]:
    """The thesis 5.4 experiments: every learned run starts from one run's case base of the original
    scene and is compared with the same scene negotiated without learning."""
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        learned = folder / "learned"
        rows.append(_learning_row("no learning", _negotiate("learning", folder / "first", learned, mode), None))
        for label, name in LEARNING_VARIANTS.items():
            fresh = _negotiate(name, folder / f"{name}-fresh", folder / f"{name}-empty", mode)
            shutil.copytree(learned, folder / f"{name}-cases")
            rows.append(_learning_row(label, _negotiate(name, folder / f"{name}-learned", folder / f"{name}-cases", mode), fresh))
    return rows


def repeat_rows(scenario: Path, runs: int = 2) -> list[dict]:
    """``scenario`` run ``runs`` times into one output folder, each run recalling the case base of the runs
    before it: wall seconds (launch to result.json), start and negotiation times, messages, coverage."""
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for k in range(runs):
            started = time.perf_counter()
            code = run(str(scenario), out=folder)
            wall = time.perf_counter() - started
            result = json.loads((Path(folder) / "result.json").read_text())
            rows.append({"run": "fresh" if k == 0 else f"repeat {k}", "exit": code, "wall_s": wall,
                         "start_s": result["start_time_s"], "negotiation_s": result["negotiation_time_s"],
                         "rounds": result["rounds"], "messages": result["messages"]["total"],
                         "coverage": result["coverage"]["all"]})
    return rows


def repeat_markdown(rows: list[dict]) -> str:
    fresh = rows[0]
    return table(["run", "exit", "wall s", "of fresh", "start s", "negotiation s", "rounds", "messages", "coverage"],
                 [[r["run"], r["exit"], f"{r['wall_s']:.1f}", f"{r['wall_s'] / fresh['wall_s']:.2f}", f"{r['start_s']:.1f}",
                   f"{r['negotiation_s']:.1f}", r["rounds"], r["messages"], f"{r['coverage']:.4f}"] for r in rows])


def learning_markdown(mode: str, rows: list[dict]) -> str:
    return table([f"{mode} mode", "messages", "fewer than without", "coverage", "coverage without",
                  "messages per agent"],
                 [[r["case"], r["messages"], "" if r["fewer"] is None else f"{r['fewer']:.0%}", f"{r['coverage']:.3f}",
                   "" if r["coverage_without"] is None else f"{r['coverage_without']:.3f}", r["per_agent"]]
                  for r in rows])


def table(headers: list[str], rows: list[list]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def markdown(rows: list[dict]) -> str:
    return table(["scenario", "N", "method", "coverage", "ratio to optimum", "global utility", "messages", "wall s"],
                 [[r["scenario"], r["N"], r["method"], f"{r['coverage']:.3f}", f"{r['ratio_to_optimum']:.3f}",
                   f"{r['global_utility']:.2f}", r["messages"], f"{r['wall_s']:.2f}"] for r in rows])


def write(rows: list[dict], out: Path, docs: Path | None, thesis: list[dict] | None = None,
          learning: dict[str, list[dict]] | None = None) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    with atomic_write(out / "bench.csv") as stream:
        stream.write(buffer.getvalue())
    table = markdown(rows)
    if thesis:
        table += THESIS_HEADER + thesis_markdown(thesis)
    if learning:
        table += LEARNING_HEADER + "\n".join(learning_markdown(mode, r) for mode, r in learning.items())
    with atomic_write(out / "bench.md") as stream:
        stream.write(table)
    if docs is not None:
        with atomic_write(docs) as stream:
            stream.write(RESULTS_HEADER + table + RESULTS_FOOTER)


RESULTS_HEADER = """# Results

Regenerated by `vantage bench --docs` (every bundled scenario, its own camera count and seed). Coverage
is the share of target area inspected by at least one camera (SPEC 4.5); the ratio is to the exact
optimum of that coverage (a MILP solved by HiGHS). Global utility is eq 4.4 with the overlap adjustment
(thesis reading, P_c = 0), as `vantage evaluate` computes it, for every method's final placement.
Agents' wall time is the negotiation time; messages count every message in the trace. Agents negotiate by
both protocols (`negotiation.protocol`, docs/protocol.md): `local`, the default (statuses go to neighbours,
every camera whose gain beats its neighbours' moves), and `global` (thesis 4.7: every camera hears every
status, one moves a round).

"""
THESIS_HEADER = """
Thesis objective (eq 4.4 with the overlap of eq 4.5, no P_c), two-camera scenarios: the exhaustive
branch-and-bound of `vantage optimum --objective thesis` against scoring every pair at once.

"""
LEARNING_HEADER = """
Case-based learning (thesis 5.4, `bench/learning.py`): the learning scene with 3 cameras; each learned
run starts from the case bases of one run of the original scene.

"""
RESULTS_FOOTER = """
Other figures (this machine, 2 cores), from the benchmarks in `bench/`:

- `bench/visibility.py`: segment tests per second against trimesh's per-camera `intersects_any` and a
  plain embreex call; feature-table time of the largest bundled scenario.
- `bench/bus.py`: FVL round trips and throughput through the router; scene-server batch throughput;
  a secure session (mTLS, access list) against a plain one: round trip 1.07x, negotiation 1.00x.
- `bench/optimum.py`: the exact optimum on a fine open mesh (a noisy sphere open at the bottom,
  17,384 facets, 496 candidates, 4 cameras): 15,055 facet groups; greedy 0.6051, `vantage optimum`
  0.6061 (its swap descent), certified bound 0.6185 (the LP relaxation without conflict rows, dual
  simplex for 10 s, then interior point; checked by its Lagrangian), gap 2.02%, in 22.9 s with
  `--gap 0.03`; without, branch and bound spends the rest of the 60 s and proves no more. Before: no
  proof after 120 s, gap 51% (the root LP by dual simplex alone takes 87 s). cell_16cams: proven
  optimal in 13.7 s (25.3 s before), by the relaxation's bound.
- `bench/scale.py`: rounds, messages per agent and negotiation time for 2 to 32 agents.
- `bench/tables.py`: plant floors' full feature tables against their coverage tables (the inspected
  facets only, computed on what each group of candidates can reach): at 256 cameras 80.5 s and 3.6 GB
  against 6.4 s and 8.7 MB; `vantage greedy` there reads the latter: 29 s, 464 MB, certified within 0.07%.
- `bench/search.py`: the object search (`task: search`), greedy against non-planning and random and
  teams of 1, 2 and 4 searchers, 100 seeded trials a setting; tables in `docs/search.md`:

![Mean P[F] after k looks for greedy, non-planning and random searches, and for teams of searchers](search_curves.png)
"""
