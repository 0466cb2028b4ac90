"""``vantage run`` of an inspection scenario: the session's processes negotiate a placement; then
``result.json`` and ``trace.jsonl``, written atomically, and the recording if asked for.

Bad input is found before anything starts (exit 2)."""
from __future__ import annotations

import dataclasses
import logging
import sys
import time
from pathlib import Path

import numpy as np

from casebase.store import record_run
from launch.recorder import write_trace
from launch.revision_follower import RevisionFollower
from launch.session import InfrastructureError, RunOptions, Session
from launch.status_line import ProgressLine, StatusLine
from protocol.exits import EXIT_INFRA, EXIT_OK, EXIT_UNCONVERGED
from protocol.messages import BROADCAST
from protocol import keys
from protocol.trace import between_routers, counts, liveness_messages
from planning.bound import certify
from scene.evaluation import Placement, evaluate, objective
from scene.invariants import agreement_violations, arrangement_violations, invariants
from scene.neighbours import neighbour_graph
from scene.output import write_json
from scene.problem import build_problem
from scene.resources import check_processes, check_session
from scene.revision import check_scene_events
from viewer.failure import warn

log = logging.getLogger(__name__)


class Progress(StatusLine):
    """The live status line: round, live agents, global utility estimate, messages."""

    def __init__(self, problem, stream=None):
        super().__init__(stream)
        self.problem = problem

    def update(self, messages: list[dict], live: int, final: bool = False) -> None:
        if not self.due(final):
            return
        targets = self.problem.scene.targets
        latest: dict[str, dict] = {}
        for message in messages:
            if message["type"] == "FVL":
                latest[message["sender"]] = message["content"]
        covered = np.zeros(targets.n_faces, dtype=bool)
        for content in latest.values():
            covered[[f for f in content["inspected"] if f < targets.n_faces]] = True
        share = float(targets.face_areas[covered].sum() / targets.face_areas.sum())
        rounds = max((m["round"] for m in messages), default=0)
        self.show(f"round {rounds:>4}  live agents {live:>3}  coverage {share:6.1%}  messages {len(messages):>6}", final)


def run_negotiation(scenario_path: str, scenario, options: RunOptions) -> int:
    """Run one negotiation; ``options.rerun`` save writes OUT/negotiation.rrd, spawn opens a live viewer,
    serve serves one to a browser for as long as the run lasts."""
    problem = build_problem(scenario)  # every input problem surfaces here, before any process starts
    check_processes(scenario)
    near = None
    if scenario.utility.mode == "coverage":  # counted by the memory check, then read by the scene server
        problem.agents_tables(ProgressLine)  # from the table cache, and by the launcher's certificate
        near = neighbour_graph(problem).entries if scenario.spec.negotiation.protocol == "local" else None
    check_session(problem, near)
    check_scene_events(problem, scenario.spec.events)
    if scenario.spec.events and not options.stay:  # lives until the arrangement after its last event
        options = dataclasses.replace(options, stay=True, end_after_events=True)
    launch = Session(scenario_path, scenario, options)
    out = Path(options.out)
    served = _served_viewer(options, launch.logs) if options.rerun == "serve" else None
    revisions: list[dict] = []
    revised: list[str] = []
    """The scene revisions made since the last arrangement was written."""
    latest: dict = {}
    """The result last written, whether it converged, and of which reports."""

    follower: RevisionFollower | None = None

    def catch_up(wait: bool = False) -> bool:
        """The launcher's problem in the scene server's latest revision, begun as soon as one is announced
        (while the cameras take it, not after they have settled; ``wait``: until it is made); whether
        one was made."""
        nonlocal problem, follower
        if launch.revisions is None:
            return False
        if follower is None:  # the first arrangement is written: events may come
            follower = RevisionFollower(problem, launch.revisions)
            follower.warm()
        made = follower.latest() if wait else follower.poll()
        if wait:
            problem = follower.problem
        revised.extend(f"scene revision {n.revision}: {n.event}" for n in made)
        if made:
            log.info("took scene revision %d: %s", made[-1].revision, made[-1].event)
        return bool(made)

    def write(finals: dict, messages: list[dict], roster) -> bool:
        """result.json and trace.jsonl of the arrangement the agents report now (a living session: of each
        new one, the earlier ones kept in ``revisions``, checked in the scene revision they were planned
        for); whether it converged, checked."""
        began = time.monotonic()
        catch_up(wait=True)
        events = (launch.events.taken() if launch.events is not None else []) + revised
        revised.clear()
        problem.scenario = scenario.model_copy(update={"cameras": roster.cameras(scenario)})
        records = roster.records
        pids = {name: r.pid for name, r in records.items()} | {name: p.pid for name, p in launch.agents.items()}
        # the survivors converged: every agent that did not fail reached its final position
        survivors = [f for f in finals.values() if f is not None]
        converged = bool(survivors) and all(f["status"] == "final" for f in survivors)
        result = build_result(problem, problem.scenario, pids, finals, messages, converged,
                              time.monotonic() - launch.started, certified=not launch.router_lost,
                              routers=roster.routers(), stopped=launch.stopped())
        converged = report_outcome(result, finals, converged, quiet=launch.router_lost)
        result["start_time_s"] = round(launch.started - launch.began, 3)  # spawn to every agent ready
        result["run"] = options.run_record(scenario_path)
        if options.stay:
            revisions.append(_revision(result, len(revisions) + 1, problem.revision, events))
            result["revisions"] = revisions
            if live_view is not None and events:
                live_view.revised(problem, events)
        write_trace(out / "trace.jsonl", messages)
        write_json(out / "result.json", result)
        log.info("wrote %s (%d messages) in %.2f s", out / "result.json", len(messages), time.monotonic() - began)
        if options.ros2:
            _publish_ros2(problem, result, options)
        latest.update(result=result, converged=converged, finals=finals)
        return converged

    try:
        live_view = None
        if options.rerun == "spawn" or served is not None:
            live_view = _live_view(problem, launch.session_id, served and served.endpoints.grpc_url)
        finals, messages, roster = launch.run_session(Progress(problem), live_view, write if options.stay else None,
                                                      catch_up)
    except InfrastructureError as error:
        log.error("infrastructure failure: %s", error)
        return EXIT_INFRA
    finally:
        launch.stop()
        if served is not None:
            served.stop()
    if latest.get("finals") != finals:  # a living session writes each arrangement as it comes
        write(finals, messages, roster)
    result, converged = latest["result"], latest["converged"]
    record_run(launch.casebase, finals, result["coverage"]["all"],
               result["messages"]["total"] - result["messages"]["liveness"])
    if launch.router_lost:
        return EXIT_INFRA
    if options.rerun == "save":
        try:
            from viewer.recording import save_recording  # rerun's import (0.6 s) only in a run that records

            save_recording(problem, messages, out / "negotiation.rrd", launch.session_id, revisions)
        except Exception as error:  # the result is written; a viewer problem is only a warning
            warn(error)
    return EXIT_OK if converged else EXIT_UNCONVERGED


def _revision(result: dict, number: int, scene_revision: int, events: list[str]) -> dict:
    """One arrangement of a living session, as result.json's ``revisions`` keeps it: checked as the whole
    result is (its invariants), with every camera's place, the scene revision it was checked in and the
    events since the arrangement before it."""
    return {"revision": number, "scene_revision": scene_revision, "events": events,
            "converged": result["converged"], "invariants": result["invariants"],
            "rounds": result["rounds"], "messages": result["messages"]["total"], "coverage": result["coverage"]["all"],
            "global_utility": result["global_utility"],
            **{key: result[key] for key in ("weighted_coverage", "weights") if key in result},
            "agents": [{key: agent[key] for key in ("id", "status", "position", "target") if key in agent}
                       for agent in result["agents"]]}


def _publish_ros2(problem, result: dict, options: RunOptions) -> None:
    """The final arrangement as ROS 2 messages on the router (viewer/ros2.py); a failure is a warning: the
    result is written."""
    from protocol.transport import client_config, open_session
    from viewer.export import arrangement_of
    from viewer.ros2 import publish

    placements = [Placement(a["id"], tuple(a["position"]), a["target"]) for a in result["agents"] if "position" in a]
    try:
        with open_session(client_config(options.connect, config_file=options.launcher_config()), options.connect) as session:
            count = publish(session, arrangement_of(problem, placements))
        log.info("published %d ROS 2 messages on %s", count, options.connect)
    except Exception as error:  # noqa: BLE001 - the run's result stands whatever the publication does
        warn(error)


def _live_view(problem, session_id: str, grpc_url: str | None = None):
    """The live viewer of ``--rerun spawn`` (or of a served one), or None with a warning if rerun cannot
    even be imported."""
    try:
        from viewer.recording import LiveView  # rerun's import (0.6 s) only in a run that draws
    except Exception as error:
        warn(error)
        return None
    return LiveView(problem, session_id, grpc_url)


def _served_viewer(options: RunOptions, logs: Path):
    """The web viewer of ``--rerun serve``, its URL said on stderr; None with a warning if it cannot start
    (the run goes on without it)."""
    from launch.served_viewer import ServedViewer

    try:
        served = ServedViewer(options.bind, options.web_port, options.grpc_port, log=logs / "rerun-serve.log")
    except Exception as error:  # noqa: BLE001 - a viewer problem is a warning, never the run's end
        warn(error)
        return None
    print(f"vantage: the negotiation is served at {served.endpoints.browser_url}", file=sys.stderr, flush=True)
    return served


def report_outcome(result: dict, finals: dict, converged: bool, quiet: bool = False) -> bool:
    """Whether the run converged, checked: never a wrong arrangement reported as converged (the result
    says so too). What stopped an unconverged run is said on stderr (``quiet``: said already)."""
    if converged and not result["invariants"]["ok"]:
        result["converged"] = False
        print(f"vantage: error: the agents ended on an arrangement that breaks the invariants: "
              f"{_violations(result)}", file=sys.stderr)
        return False
    if not converged and not quiet:
        print(f"vantage: not converged: {_why_stopped(finals)}"
              + ("" if result["invariants"]["ok"] else f"; the arrangement breaks the invariants: {_violations(result)}"),
              file=sys.stderr)
    return converged


def _violations(result: dict) -> str:
    violations = result["invariants"]["violations"]
    more = f" (and {len(violations) - 3} more in result.json)" if len(violations) > 3 else ""
    return "; ".join(violations[:3]) + more


def _why_stopped(finals: dict) -> str:
    """Which agents stopped short of a final position, and what stopped them (their FINAL reports)."""
    reasons: dict[str, list[str]] = {}
    for name, final in finals.items():
        if final is None:
            reasons.setdefault("failed (no final report: see its log)", []).append(name)
        elif final["status"] != "final":
            reasons.setdefault(f"stopped at {final.get('stopped_by') or 'an unknown cause'}", []).append(name)
    parts = [f"{len(names)} of {len(finals)} agents {why} ({', '.join(names[:3])}{', ...' if len(names) > 3 else ''})"
             for why, names in reasons.items()]
    hint = "; raise that limit in the scenario's negotiation: block" if any("negotiation." in why for why in reasons) else ""
    return "; ".join(parts) + hint


def build_result(problem, scenario, pids, finals, messages, converged, elapsed, certified: bool = True,
                 routers: dict[str, str] | None = None, stopped: frozenset[str] = frozenset()) -> dict:
    """result.json of a negotiation: each camera's place and utility, coverage, invariants, messages, and in
    coverage mode the certificate (a run's, or a simulation's). ``routers``: agent -> the router it was a
    client of (a real run's: how many messages crossed between routers is counted); ``stopped``: cameras
    that left a living session on request (a stop event), whose status says so instead of failed."""
    # a camera that failed (no final report: killed, hung) inspects nothing: it counts for no coverage
    placements = {camera.id: Placement(camera.id, tuple(final["position"]), final["target"])
                  for camera in scenario.cameras if (final := finals.get(camera.id)) is not None}
    report = evaluate(problem, list(placements.values()))
    views = {name: final["view"] for name, final in finals.items() if final is not None and "view" in final}
    graph = neighbour_graph(problem)
    local = scenario.spec.negotiation.protocol == "local"
    violations = arrangement_violations(problem, list(placements.values()))
    violations += agreement_violations(views, {name: p.position for name, p in placements.items()},
                                       graph.neighbours if local else None)
    by_type, by_agent = counts(messages)
    evaluated = {agent["id"]: agent for agent in report["agents"]}
    agents = []
    for camera in scenario.cameras:
        final = finals.get(camera.id)
        entry = {"id": camera.id, "pid": pids.get(camera.id),
                 "status": final["status"] if final else "stopped" if camera.id in stopped else "failed"}
        if routers and camera.id in routers:
            entry["router"] = routers[camera.id]
        if camera.id in evaluated:
            e = evaluated[camera.id]
            entry |= {"position": e["position"], "target": e["target"], "look_at": e["look_at"],
                      "utility": e["utility"], "adjusted_utility": e["adjusted_utility"]}
        entry["messages_sent"] = dict(sorted(by_agent.get(camera.id, {}).items()))
        if final is not None:
            entry["messages_received"] = final.get("received", 0)
            entry["messages_dropped"] = final.get("dropped", {})
        entry["neighbours"] = len(graph.neighbours.get(camera.id, ()))
        agents.append(entry)
    rounds = max((m["round"] for m in messages), default=0)
    # the last round a camera moved in (an intention announced to all): the rounds after it are the wait
    # for the end to be known (docs/protocol.md, "Termination")
    last_move = max((m["round"] for m in messages if m["type"] == "FVL" and m["receiver"] == BROADCAST), default=0)
    result = {"scenario": scenario.name, "seed": scenario.seed, "utility_mode": scenario.utility.mode,
              "protocol": scenario.spec.negotiation.protocol,
              "converged": converged, "rounds": rounds, "last_move_round": last_move, "negotiation_time_s": round(elapsed, 3), "agents": agents,
              "global_utility": report["global_utility"], "coverage": report["coverage"],
              "invariants": invariants(violations), "neighbours": graph.degree(),
              "messages": {"total": len(messages), "by_type": dict(sorted(by_type.items())),
                           "liveness": liveness_messages(messages), "dropped": _dropped_totals(finals),
                           "ignored": sum((final or {}).get("ignored", 0) for final in finals.values()),
                           "delivered": sum((final or {}).get("received", 0) for final in finals.values())}}
    result |= {key: report[key] for key in ("weighted_coverage", "weights") if key in report}
    if routers:
        result["routers"] = len(set(routers.values()))
        result["messages"]["between_routers"] = between_routers(messages, routers, _hearers(scenario, graph, local))
    if scenario.utility.mode == "coverage" and not certified:  # the router died: exit 4 without seconds of LP
        result |= {"bound": None, "bound_method": "none: the router was lost", "gap": None}
    elif scenario.utility.mode == "coverage":
        result |= certify(problem, list(placements.values()), objective(report))
    return result


def _hearers(scenario, graph, local: bool):
    """sender -> the cameras its broadcasts reach: under the local protocol those subscribed to its
    entry's group (protocol/keys.py), else every other camera."""
    entry_of = {camera.id: camera.entry for camera in scenario.cameras}
    groups = {entry: keys.groups_of(entry, graph.entries) for entry in set(entry_of.values())}

    def hearers(sender: str) -> list[str]:
        if sender not in entry_of:
            return []
        group = groups[entry_of[sender]][0]
        return [name for name, entry in entry_of.items() if name != sender and (
            not local or keys.ANY_GROUP in (group, groups[entry][0]) or group in groups[entry][1])]
    return hearers


def _dropped_totals(finals: dict) -> dict[str, int]:
    """Messages the agents dropped (malformed, foreign, oversize, duplicate, unknown sender), summed."""
    totals: dict[str, int] = {}
    for final in finals.values():
        for reason, count in (final or {}).get("dropped", {}).items():
            totals[reason] = totals.get(reason, 0) + count
    return dict(sorted(totals.items()))
