"""``vantage run`` of a ``task: search`` scenario: the router, the scene server (holding the true
target) and one search agent process per camera; writes ``result.json`` and ``trace.jsonl``."""
from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from launch.session import InfrastructureError, RunOptions, Session
from launch.status_line import StatusLine
from protocol.exits import EXIT_INFRA, EXIT_OK, EXIT_UNCONVERGED
from launch.recorder import write_trace
from protocol.trace import counts
from scene.output import write_json
from scene.resources import check_agents
from search.belief import CubeGrid
from search.team import DetectionCurve, LookRecord, SearchOutcome, outcome_of
from viewer.failure import warn

log = logging.getLogger(__name__)


class SearchProgress(StatusLine):
    """The live status line: looks, moves, live agents, P[F] so far (updated with the new messages only;
    P[F] of a set of looks does not depend on their order, seed Lemma 2)."""

    def __init__(self, scenario, stream=None):
        super().__init__(stream, every_s=0.5)
        self.curve = DetectionCurve(scenario.spec.search, CubeGrid.of(scenario.spec.search))
        self.detection, self.looks, self.moves, self._fed = 0.0, 0, 0, 0

    def update(self, messages: list[dict], live: int, final: bool = False) -> None:
        for message in messages[self._fed:]:
            if message["type"] == "LOOK":
                self.looks += 1
                self.detection = self.curve.add(np.asarray(message["content"]["cubes"], dtype=np.int64),
                                                np.asarray(message["content"]["b"], dtype=float))
            elif message["type"] == "MOVE":
                self.moves += 1
        self._fed = len(messages)
        if self.due(final):
            self.show(f"looks {self.looks:>4}  moves {self.moves:>3}  live agents {live:>3}  "
                      f"P[F] {self.detection:6.1%}  messages {len(messages):>6}", final)


def outcome_from_trace(spec, grid: CubeGrid, ids: list[str], messages: list[dict]) -> SearchOutcome:
    """The outcome of a run from its messages: each LOOK with the RESULT of the same sender and seq."""
    detected = {(m["sender"], m["content"]["seq"]): m["content"]["detected"] for m in messages if m["type"] == "RESULT"}
    looks = {(m["sender"], m["content"]["seq"]): m["content"] for m in messages if m["type"] == "LOOK"}
    records = [LookRecord(ids.index(sender), look["start_s"], look["end_s"], np.asarray(look["cubes"], dtype=np.int64),
                          np.asarray(look["b"], dtype=float), detected[(sender, seq)])
               for (sender, seq), look in looks.items() if (sender, seq) in detected and sender in ids]
    moves = len({(m["sender"], m["content"]["seq"]) for m in messages if m["type"] == "MOVE"})
    return outcome_of(spec, grid, records, moves)


def search_result(scenario, pids: dict, finals: dict, messages: list[dict], elapsed: float) -> dict:
    spec = scenario.spec.search
    ids = [camera.id for camera in scenario.cameras]
    outcome = outcome_from_trace(spec, CubeGrid.of(spec), ids, messages)
    by_type, by_agent = counts(messages)
    agents = []
    for camera in scenario.cameras:
        final = finals.get(camera.id)
        entry = {"id": camera.id, "pid": pids[camera.id], "status": final["status"] if final else "failed"}
        if final is not None:
            entry |= {"reason": final["reason"], "clock_s": final["clock_s"], "looks": final["looks"],
                      "path": final["path"], "position": final["position"], "messages_dropped": final["dropped"]}
        entry["messages_sent"] = dict(sorted(by_agent.get(camera.id, {}).items()))
        agents.append(entry)
    return {"task": "search", "scenario": scenario.name, "seed": scenario.seed, "strategy": spec.strategy,
            "found": outcome.found, "found_by": ids[outcome.finder] if outcome.found else None,
            "time_s": outcome.time_s, "actions": outcome.actions, "looks": outcome.looks, "moves": outcome.moves,
            "detection_curve": outcome.curve, "wall_time_s": round(elapsed, 3), "agents": agents,
            "messages": {"total": len(messages), "by_type": dict(sorted(by_type.items()))}}


def run_search(scenario_path: str, scenario, options: RunOptions) -> int:
    """``options.rerun``: off, save (OUT/search.rrd) or spawn (a viewer, once the search has ended)."""
    check_agents(scenario)
    launch = Session(scenario_path, scenario, options)
    out = Path(options.out)
    try:
        finals, messages, _ = launch.run_session(SearchProgress(scenario))
    except InfrastructureError as error:
        log.error("infrastructure failure: %s", error)
        return EXIT_INFRA
    finally:
        launch.stop()
    pids = {name: p.pid for name, p in launch.agents.items()}
    result = search_result(scenario, pids, finals, messages, time.monotonic() - launch.started)
    result["run"] = options.run_record(scenario_path)
    write_trace(out / "trace.jsonl", messages)
    write_json(out / "result.json", result)
    if launch.router_lost:
        return EXIT_INFRA
    _record(options.rerun, scenario, messages, out / "search.rrd", launch.session_id)
    # as in a negotiation: the search ended if every searcher that did not fail ended it
    return EXIT_OK if any(f is not None for f in finals.values()) else EXIT_UNCONVERGED


def _record(rerun: str, scenario, messages: list[dict], path: Path, session_id: str) -> None:
    """The rerun recording, if asked for: a failure is a warning, the result is written already."""
    if rerun == "off":
        return
    try:
        from viewer.recording import save_search_recording, spawn_search_recording  # rerun's import: 0.6 s

        if rerun == "save":
            save_search_recording(scenario, messages, path, session_id)
        elif rerun == "spawn":
            spawn_search_recording(scenario, messages, session_id)
    except Exception as error:
        warn(error)
