"""Object search benchmark: greedy against non-planning and random, and teams of 1, 2 and 4 searchers.

    .venv/bin/python bench/search.py [--trials 100] [--docs]

Each trial draws the true target from a distribution (the prior itself when the prior is correct) and
runs the searchers of search/team.py (the same decisions the search agent processes take, in one
process) on a bundled scene. Printed per setting: found share, mean looks (actions) and simulated
seconds to detection over the trials that found it, and the mean P[F] (eq 6) after 1, 2, 5, 10 and 20
looks, from the same searchers planning 40 looks with detections ignored (the allocations F of the
seed's figure 12).
``--docs`` writes docs/search.md and docs/search_curves.png.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from protocol.exits import EXIT_TERMINATED  # noqa: E402
from protocol.transport import exit_on_sigterm  # noqa: E402
from scene.scenario import load_scenario  # noqa: E402
from search.belief import Belief, CubeGrid  # noqa: E402
from search.team import simulate  # noqa: E402
from search.world import SearchWorld, load_meshes, load_triangles  # noqa: E402

CURVE_AT = (1, 2, 5, 10, 20)
PLANNED_LOOKS = 40
PLANS = 10
"""Planned allocations per setting: greedy and non-planning ones depend on nothing random, random ones do."""
TEAM_STARTS = [(4.5, 1.0), (0.5, 4.5), (4.5, 4.5), (0.5, 0.5)]


@dataclass
class Setting:
    name: str
    scenario: str
    strategy: str
    searchers: int = 1
    truth: str = "prior"
    """Where the true target is drawn from: the prior, or a box (min, max) the prior does not favour."""
    truth_box: tuple | None = None
    starts: list | None = None


SETTINGS = [
    *[Setting(f"sim2 sigma={s} {strategy}", f"search_sim2_sigma{s.replace('.', '_')}", strategy)
      for s in ("0.5", "1.5", "5.0") for strategy in ("greedy", "non-planning", "random")],
    *[Setting(f"office correct prior {strategy}", "search_office", strategy, starts=[(1.6, 2.9)])
      for strategy in ("greedy", "non-planning", "random")],
    *[Setting(f"office misleading prior {strategy}", "search_office", strategy, truth="box",
              truth_box=((2.4, 0.3, 0.75), (3.6, 1.1, 1.05)), starts=[(1.6, 2.9)])
      for strategy in ("greedy", "non-planning")],
    *[Setting(f"sim1 greedy, {n} searcher{'s' if n > 1 else ''}", "search_sim1", "greedy", searchers=n,
              starts=TEAM_STARTS[:n]) for n in (1, 2, 4)],
]


def free_cubes(meshes: dict, grid: CubeGrid) -> np.ndarray:
    """(n,) bool: cube centres outside every object's bounding box but the room's own shell."""
    centres = grid.centres()
    free = np.ones(len(centres), dtype=bool)
    for name, mesh in meshes.items():
        if name != "Room":
            low, high = mesh.bounds
            free &= ~np.all((centres >= low) & (centres <= high), axis=1)
    return free


def targets(setting: Setting, spec, grid: CubeGrid, free: np.ndarray, trials: int) -> np.ndarray:
    """(trials, 3) float: true target positions, drawn with a fixed seed."""
    rng = np.random.default_rng(2026)
    centres = grid.centres()
    if setting.truth == "prior":
        weights = Belief.prior(spec, grid).p * free
    else:
        low, high = map(np.asarray, setting.truth_box)
        weights = np.all((centres >= low) & (centres <= high), axis=1) * free * 1.0
    cubes = rng.choice(len(centres), size=trials, p=weights / weights.sum())
    return centres[cubes] + rng.uniform(-0.5, 0.5, size=(trials, 3)) * grid.edge


def run_setting(setting: Setting, trials: int) -> dict:
    scenario = load_scenario(ROOT / "scenarios" / f"{setting.scenario}.yaml")
    spec = scenario.spec.search
    if setting.starts:
        spec = spec.model_copy(update={"starts": [list(s) for s in setting.starts]})
    grid = CubeGrid.of(spec)
    meshes = load_meshes(scenario)
    world = SearchWorld(spec, load_triangles(scenario, meshes), scenario.seed)
    cache: dict = {}
    outcomes = [simulate(spec, world.trial(target, seed=trial), setting.searchers, seed=trial,
                         strategy=setting.strategy, cache=cache)
                for trial, target in enumerate(targets(setting, spec, grid, free_cubes(meshes, grid), trials))]
    found = [o for o in outcomes if o.found]
    plans = [simulate(spec, world, setting.searchers, seed=trial, strategy=setting.strategy, cache=cache,
                      planned_looks=PLANNED_LOOKS) for trial in range(min(trials, PLANS))]
    curves = np.array([[o.curve[min(k, len(o.curve)) - 1] if o.curve else 0.0 for k in range(1, PLANNED_LOOKS + 1)]
                       for o in plans])
    return {"setting": setting, "found": len(found) / len(outcomes),
            "actions": float(np.mean([o.actions for o in found])) if found else float("nan"),
            "time_s": float(np.mean([o.time_s for o in found])) if found else float("nan"),
            "curve": curves.mean(axis=0)}


def table(rows: list[dict]) -> list[str]:
    lines = ["| setting | found | looks to detection | time to detection, s | " + " | ".join(f"P[F] after {k}" for k in CURVE_AT) + " |",
             "|---|---|---|---|" + "---|" * len(CURVE_AT)]
    for row in rows:
        lines.append(f"| {row['setting'].name} | {row['found']:.0%} | {row['actions']:.1f} | {row['time_s']:.1f} | "
                     + " | ".join(f"{row['curve'][k - 1]:.3f}" for k in CURVE_AT) + " |")
    return lines


def ratios(rows: list[dict]) -> list[str]:
    by_name = {row["setting"].name: row for row in rows}
    lines = []
    for prior in ("sim2 sigma=0.5", "sim2 sigma=1.5", "sim2 sigma=5.0", "office correct prior", "office misleading prior"):
        greedy, plain = by_name[f"{prior} greedy"], by_name[f"{prior} non-planning"]
        lines.append(f"{prior}: non-planning / greedy looks = {plain['actions'] / greedy['actions']:.2f}")
    one = by_name["sim1 greedy, 1 searcher"]
    for n in (2, 4):
        team = by_name[f"sim1 greedy, {n} searchers"]
        lines.append(f"sim1: {n} searchers' time / 1 searcher's = {team['time_s'] / one['time_s']:.2f}")
    return lines


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = ["sim2 sigma=0.5", "sim2 sigma=1.5", "sim2 sigma=5.0", "office correct prior", "office misleading prior", "sim1"]
    figure, axes = plt.subplots(2, 3, figsize=(13, 7), sharey=True)
    for axis, group in zip(axes.ravel(), groups):
        for row in rows:
            if row["setting"].name.startswith(group):
                label = row["setting"].name[len(group):].strip(" ,")
                axis.plot(np.arange(1, len(row["curve"]) + 1), row["curve"], label=label)
        axis.set_title(group)
        axis.set_xlabel("looks")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8)
    for axis in axes[:, 0]:
        axis.set_ylabel("mean P[F]")
    figure.tight_layout()
    figure.savefig(path, dpi=110)


def main(trials: int, docs: bool) -> None:
    rows = []
    for setting in SETTINGS:
        started = time.monotonic()
        rows.append(run_setting(setting, trials))
        print(f"{setting.name}: {time.monotonic() - started:.1f} s", file=sys.stderr, flush=True)
    lines = table(rows) + [""] + ratios(rows)
    print("\n".join(lines))
    if docs:
        plot(rows, ROOT / "docs" / "search_curves.png")
        (ROOT / "docs" / "search.md").write_text(
            "# Object search results\n\nRegenerated by `python bench/search.py --docs` "
            f"({trials} trials a setting; targets drawn from the prior, or from table E's top for the misleading "
            "prior; looks and time averaged over the trials that found the target).\n\n"
            + "\n".join(table(rows)) + "\n\n" + "\n".join(f"- {line}" for line in ratios(rows))
            + "\n\nHow to read it: the seed's table 3 compares looks until the target is in view with a "
            "correct prior (plan: 1-2.5, non-planning: 8-10) and a misleading one (plan slower than "
            "non-planning); its figure 12 shows the gain shrinking as the prior widens (sigma 5, 15, 50 "
            "units = 0.5, 1.5, 5 m here). P[F] is the searchers' own estimate (eq 6) for 40 planned looks, so "
            "it is the same for a correct and a misleading prior; what differs is where the target really is."
            + "\n\n![P[F] curves](search_curves.png)\n")


if __name__ == "__main__":
    exit_on_sigterm(EXIT_TERMINATED)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--docs", action="store_true", help="write docs/search.md and docs/search_curves.png")
    arguments = parser.parse_args()
    main(arguments.trials, arguments.docs)
