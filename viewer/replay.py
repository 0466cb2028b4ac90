"""``vantage replay``: the recording of a past run, rebuilt offline from its ``trace.jsonl``.

The trace holds the messages; the scene comes from the scenario the run used,
named in the ``result.json`` beside the trace (or given with ``--scenario``).
"""
from __future__ import annotations

from pathlib import Path

from scene.errors import InputError
from scene.evaluation import revisions_beside, run_settings
from scene.problem import build_problem
from scene.scenario import load_scenario
from viewer.negotiation import NegotiationLog
from viewer.recording import save_recording


def _run_of(trace_path: Path) -> dict:
    result_path = trace_path.with_name("result.json")
    if not result_path.is_file():
        raise InputError(trace_path, "--scenario", f"no {result_path.name} beside the trace: name the scenario")
    return run_settings(result_path)


def replay(messages: list[dict], trace: str, rrd: str, scenario: str | None = None, agents: int | None = None,
           seed: int | None = None, mode: str | None = None) -> NegotiationLog:
    """Write ``rrd`` from the ``messages`` read from the trace file ``trace``; the run's settings come from
    the result file beside it unless a scenario is given."""
    problem, session = replayed_problem(messages, trace, scenario, agents, seed, mode)
    return save_recording(problem, messages, rrd, session, revisions_beside(trace))


def replayed_problem(messages: list[dict], trace: str, scenario: str | None = None, agents: int | None = None,
                     seed: int | None = None, mode: str | None = None):
    """(the problem of the run that wrote the trace file ``trace``, its session id)."""
    trace_path = Path(trace)
    if scenario is None:
        run = _run_of(trace_path)
        scenario, agents = run["path"], run["agents"]
        seed, mode = (seed if seed is not None else run["seed"]), (mode or run["mode"])
    problem = build_problem(load_scenario(scenario, agents=agents, seed=seed, mode=mode))
    unknown = sorted({m["sender"] for m in messages} - {camera.id for camera in problem.scenario.cameras})
    if unknown:
        raise InputError(trace_path, "sender", f"camera {unknown[0]!r} is not in {scenario}")
    return problem, messages[0]["session"] if messages else "replay"
