"""``vantage run``: one session of the scenario's task, a negotiation or an object search."""
from __future__ import annotations

from launch.negotiation import run_negotiation
from launch.object_search import run_search
from launch.session import RunOptions
from scene.scenario import load_scenario


def run(scenario_path: str, **options) -> int:
    """Run the scenario with :class:`~launch.session.RunOptions` ``options``; the exit code of the run."""
    options = RunOptions(**options)
    scenario = load_scenario(scenario_path, agents=options.agents, seed=options.seed, mode=options.mode)
    if scenario.spec.task == "search":
        return run_search(scenario_path, scenario, options)
    return run_negotiation(scenario_path, scenario, options)
