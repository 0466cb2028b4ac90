"""``vantage sweep``: how many cameras a coverage goal takes, by each method, for a range of counts.

For each count N of the scenario's first camera entry: the agents' negotiation (a real ``vantage run``
in coverage mode), the sequential greedy baseline and the exact optimum (HiGHS, with its time limit
and gap). The feature tables are computed once: every run's scene server reads them from the cache,
and greedy and the optimum take them from the same problem. Each row's result.json is kept under the
output folder; ``sweep.json`` lists the rows and the fewest cameras that reach the goal, ``sweep.png``
plots coverage against cameras.
"""
from __future__ import annotations

import json
import time
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

from launch.process import start_bus
from launch.run import run
from planning.bound import certify
from protocol.exits import EXIT_OK, EXIT_UNCONVERGED
from protocol.transport import lease_for
from planning.errors import NoArrangement
from planning.instance import actions_in_file, complete, greedy_actions, instance_of, placements_of
from planning.optimum import solve_coverage
from scene.errors import InputError
from scene.evaluation import evaluate, objective
from scene.output import atomic_write, check_output_folder, write_json
from scene.problem import build_problem
from scene.scenario import load_scenario

METHODS = ("agents", "greedy", "optimum")
MAX_COUNTS = 256
"""Camera counts one sweep takes: each is a whole run, an optimum and a greedy placement."""


def parse_counts(text: str) -> list[int]:
    """``1..8`` or ``1,2,4``: camera counts, each >= 1, ascending, no repeats (InputError otherwise)."""
    try:
        if ".." in text:
            low, high = (int(part) for part in text.split("..", 1))
            if high - low >= MAX_COUNTS:  # before the list is made: 1..1000000000 would fill the memory
                raise InputError("--agents", "(value)", f"{text!r}: at most {MAX_COUNTS} counts a sweep")
            counts = list(range(low, high + 1))
        else:
            counts = sorted({int(part) for part in text.split(",")})
    except ValueError:
        raise InputError("--agents", "(value)", f"{text!r} is not a range A..B or a list A,B,C of counts") from None
    if not counts or counts[0] < 1:
        raise InputError("--agents", "(value)", f"{text!r}: counts must be at least 1")
    if len(counts) > MAX_COUNTS:
        raise InputError("--agents", "(value)", f"{text!r}: at most {MAX_COUNTS} counts a sweep")
    return counts


def sweep(scenario_path: str, counts: list[int], methods: tuple[str, ...], goal: float | None, out: str,
          time_limit_s: float = 120.0, progress: Callable[[int, int], None] | None = None) -> dict:
    """Run every method at every count; returns (and writes) the content of ``sweep.json``."""
    folder = check_output_folder(out, "--out")
    # the largest count first: one that the room cannot hold is bad input, before any run
    problem = build_problem(load_scenario(scenario_path, agents=counts[-1], mode="coverage"))
    for entry in problem.models:  # once for the whole sweep: the runs' scene servers read the cache
        problem.features(entry)
    rows, done, total = [], 0, len(counts) * len(methods)
    with _bus_for(problem.scenario, "agents" in methods) as connect:
        for n in counts:
            problem.scenario = load_scenario(scenario_path, agents=n, mode="coverage")
            for method in methods:
                rows.append(_row(problem, scenario_path, method, n, folder, time_limit_s, connect))
                done += 1
                if progress is not None:
                    progress(done, total)
    sweep_json = {"scenario": str(scenario_path), "goal": goal, "rows": rows,
                  "fewest": {m: fewest(rows, m, goal) for m in methods}}
    write_json(folder / "sweep.json", sweep_json)
    plot(sweep_json, folder / "sweep.png")
    return sweep_json


@contextmanager
def _bus_for(scenario, wanted: bool):
    """One router for all the agents' runs of a sweep (each a session of its own on it), stopped at its end:
    a router of its own for each of up to 256 counts cost a process start each; None if no run needs one."""
    if not wanted:
        yield None
        return
    bus, endpoint = start_bus("--lease-s", str(lease_for(scenario.spec.negotiation.liveness_timeout_s)), name="sweep-bus")
    try:
        yield endpoint
    finally:
        bus.stop()


def _row(problem, scenario_path: str, method: str, n: int, folder: Path, time_limit_s: float,
         connect: str | None) -> dict:
    started = time.monotonic()
    result_path = folder / f"{method}-{n}" / "result.json"
    row = {"agents": n, "method": method}
    if method == "agents":
        # each count's agents start from an empty case base of their own: a sweep is one scenario, not a course
        code = run(scenario_path, agents=n, mode="coverage", out=str(result_path.parent),
                   casebase=str(result_path.parent / "casebase"), connect=connect)
        row["exit"] = code
        if code not in (EXIT_OK, EXIT_UNCONVERGED) or not result_path.is_file():  # it wrote no result to read
            return row | {"coverage": None, "converged": False, "time_s": round(time.monotonic() - started, 3),
                          "note": f"the run failed (exit {code}); its logs are in {result_path.parent / 'logs'}"}
        result = json.loads(result_path.read_text())
        row |= {"converged": result["converged"], "bound": result.get("bound")}
    else:
        instance = instance_of(problem)  # once for the method and its certificate
        try:
            if method == "greedy":
                placements = placements_of(problem, complete(instance, greedy_actions(instance), "greedy"))
            else:
                agents = folder / f"agents-{n}" / "result.json"  # the agents' arrangement, when they ran first
                starts = [actions_in_file(problem, agents, "agents")] if agents.exists() else []
                solution = solve_coverage(instance, time_limit_s, starts=starts)
                placements = placements_of(problem, solution.actions)
                row |= {"optimal": solution.optimal, "mip_gap": solution.gap, "optimum_bound": solution.bound,
                        "optimum_bound_method": solution.bound_method}
        except NoArrangement as error:  # too many cameras for the room: a row without coverage, not an error
            return row | {"coverage": None, "note": str(error), "time_s": round(time.monotonic() - started, 3)}
        result = evaluate(problem, placements) | {"method": method}
        result |= certify(problem, placements, objective(result), instance)
        result_path.parent.mkdir(parents=True, exist_ok=True)
        write_json(result_path, result)
    row |= {"coverage": result["coverage"]["all"], "time_s": round(time.monotonic() - started, 3),
            "result": str(result_path.relative_to(folder))}
    return row


def fewest(rows: list[dict], method: str, goal: float | None) -> int | None:
    """The fewest cameras whose ``method`` row reaches ``goal`` (None: no count swept does)."""
    if goal is None:
        return None
    reached = [row["agents"] for row in rows
               if row["method"] == method and row["coverage"] is not None and row["coverage"] >= goal - 1e-12]
    return min(reached, default=None)


def plot(sweep_json: dict, path: Path) -> None:
    """Coverage against cameras, a line per method, the agents' certified bound as a band, the goal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    figure, axes = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    rows = sweep_json["rows"]
    for method, marker in zip(METHODS, ("o", "s", "^")):
        mine = [row for row in rows if row["method"] == method and row["coverage"] is not None]
        if mine:  # markers of their own: the methods often coincide
            axes.plot([r["agents"] for r in mine], [100 * r["coverage"] for r in mine], marker=marker, label=method,
                      fillstyle="none", markersize=9 - 2 * METHODS.index(method))
    bounded = [r for r in rows if r["method"] == "agents" and r.get("bound") is not None]
    if bounded:
        axes.fill_between([r["agents"] for r in bounded], [100 * r["coverage"] for r in bounded],
                          [100 * r["bound"] for r in bounded], alpha=0.2, label="agents to proven bound")
    if sweep_json["goal"] is not None:
        axes.axhline(100 * sweep_json["goal"], color="grey", linestyle="--", label=f"goal {sweep_json['goal']:.0%}")
    axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    axes.set_xlabel("cameras")
    axes.set_ylabel("coverage of target area (%)")
    axes.set_title(Path(sweep_json["scenario"]).stem)
    axes.legend()
    figure.tight_layout()
    with atomic_write(path, "wb") as stream:
        figure.savefig(stream, format="png")
    plt.close(figure)
