"""``vantage run``: the router, the scene server and one agent process per camera, then the results.

Bad input is found before anything starts (exit 2). Every process started
here is stopped here, whatever happens (exit 4 if one of them fails to come
up). ``result.json`` and ``trace.jsonl`` are written atomically at the end.
"""
from __future__ import annotations

import json
import signal
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import zenoh

from agents.joiners import Joiners
from agents.process import ChildProcess, vantage_command
from agents.process_faults import ProcessFaults
from agents.trace import TraceRecorder, counts, liveness_messages, write_trace
from protocol.transport import RouterWatch, client_config, free_endpoint, lease_for
from scene.evaluation import Placement, evaluate
from scene.errors import InputError
from scene.output import write_json
from scene.problem import build_problem
from scene.scenario import load_scenario
from viewer.recording import LiveView, save_recording, warn

EXIT_OK, EXIT_UNCONVERGED, EXIT_INFRA = 0, 3, 4
STARTUP_S = 300.0


class InfrastructureError(Exception):
    """A process of the run could not be started or died unexpectedly."""


def _common_args(agents: int | None, seed: int | None, mode: str | None) -> list[str]:
    extra = [] if mode is None else ["--mode", mode]
    if agents is not None:
        extra += ["--agents", str(agents)]
    if seed is not None:
        extra += ["--seed", str(seed)]
    return extra


class StatusLine:
    """One line rewritten in place on a terminal (only the final one elsewhere), at most every ``every_s``."""

    def __init__(self, stream=sys.stderr, every_s: float = 0.25):
        self.stream, self.every_s, self._last = stream, every_s, 0.0

    def due(self, final: bool) -> bool:
        now = time.monotonic()
        if not final and now - self._last < self.every_s:
            return False
        self._last = now
        return True

    def show(self, text: str, final: bool) -> None:
        if self.stream.isatty():
            self.stream.write("\r" + text + ("\n" if final else ""))
        elif final:
            self.stream.write(text + "\n")
        self.stream.flush()


class Progress(StatusLine):
    """The live status line: round, live agents, global utility estimate, messages."""

    def __init__(self, problem, stream=sys.stderr):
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


class _Launch:
    """The processes of one run (all stopped at the end, whatever happens) and what the run learned."""

    def __init__(self, scenario_path: str, scenario, session_id: str, extra: list[str], casebase: str, logs: Path):
        self.scenario_path, self.scenario, self.session_id = scenario_path, scenario, session_id
        self.extra, self.casebase, self.logs = extra, casebase, logs
        self.negotiation = scenario.spec.negotiation
        self.processes: list[ChildProcess] = []
        self.agents: dict[str, ChildProcess] = {}
        self.servers: list[ChildProcess] = []
        self.router_lost = False
        self.started = time.monotonic()
        """When the negotiation began: every agent was ready."""

    def _start(self, command: list[str], name: str) -> ChildProcess:
        process = ChildProcess(command, name, log=self.logs / f"{name}.log")
        self.processes.append(process)
        return process

    def start_bus(self) -> str:
        endpoint = free_endpoint()
        bus = self._start(vantage_command("bus", "--listen", endpoint, "--lease-s",
                                          str(lease_for(self.negotiation.liveness_timeout_s))), "bus")
        _ready(bus, 30)
        return endpoint

    def _server_command(self, connect: str) -> list[str]:
        return vantage_command("scene-server", self.scenario_path, "--connect", connect, "--session", self.session_id,
                               *self.extra)

    def start_scene_server(self, connect: str) -> None:
        self.connect = connect
        self.servers.append(self._start(self._server_command(connect), "scene-server"))
        _ready(self.servers[0], STARTUP_S)

    def restart_scene_server(self) -> None:
        # not waited for (the old one is reaped at the end): running agents hold their tables
        self.servers[-1].signal(signal.SIGTERM)
        self.servers.append(self._start(self._server_command(self.connect), f"scene-server-{len(self.servers) + 1}"))

    def start_agents(self, reverse: bool, start_delays: dict[str, float]) -> None:
        for camera in reversed(self.scenario.cameras) if reverse else self.scenario.cameras:
            time.sleep(start_delays.get(camera.id, 0.0))
            command = vantage_command("agent", "--scenario", self.scenario_path, "--id", camera.id, "--connect",
                                      self.connect, "--session", self.session_id, "--casebase", self.casebase,
                                      *self.extra)
            self.agents[camera.id] = self._start(command, camera.id)
        for process in self.agents.values():
            _ready(process, STARTUP_S)
        self.started = time.monotonic()

    def watch(self, session: zenoh.Session, recorder: TraceRecorder, joiners: Joiners, live_view, progress) -> None:
        """Until every agent has exited: progress, the viewer, joining cameras, injected faults, the router."""
        router = RouterWatch(session, self.negotiation.liveness_timeout_s)
        faults = ProcessFaults(self.scenario.spec.faults, self.agents, self.restart_scene_server)
        deadline = self.started + self.negotiation.timeout_s + 30.0
        while time.monotonic() < deadline:
            live = [p for p in self.agents.values() if p.popen.poll() is None]
            messages = recorder.snapshot()
            progress.update(messages, len(live))
            if live_view is not None:
                live_view.feed(messages)
            joiners.poll()
            if not live:
                return
            faults.fire(max((m["round"] for m in messages), default=0), time.monotonic() - self.started)
            if not self.router_lost and router.lost(time.monotonic()):
                self.router_lost = True
                print(f"vantage: error: lost the router at {self.connect}; writing the best arrangement so far",
                      file=sys.stderr, flush=True)
                # the agents noticed too, as long ago, and report what they hold as they stop
                deadline = min(deadline, time.monotonic() + self.negotiation.liveness_timeout_s)
            time.sleep(0.05)

    def run_session(self, connect: str | None, config_file: str | None, progress, live_view=None, reverse: bool = False,
                    start_delays: dict[str, float] | None = None) -> tuple[dict, list[dict], Joiners]:
        """The bus (unless ``connect`` names one), the scene server and the agents, watched to the end:
        (each agent's final report, every message, the joiners); raises InfrastructureError."""
        connect = connect or self.start_bus()
        with zenoh.open(client_config(connect, lease_for(self.negotiation.liveness_timeout_s), config_file)) as session:
            recorder = TraceRecorder(session, self.session_id, {camera.id for camera in self.scenario.cameras})
            joiners = Joiners(session, self.session_id, self.scenario, recorder)
            self.start_scene_server(connect)
            self.start_agents(reverse, start_delays or {})
            self.watch(session, recorder, joiners, live_view, progress)
            finals = self.finals(recorder) | joiners.finals(recorder.snapshot())
            messages = recorder.snapshot()
            progress.update(messages, 0, final=True)
            recorder.close()
            joiners.close()
        if live_view is not None:
            live_view.feed(messages)
            live_view.finish()
        return finals, messages, joiners

    def finals(self, recorder: TraceRecorder) -> dict[str, dict | None]:
        """Each agent's FINAL report (None: it failed), once the trace holds what they say they sent."""
        finals = {name: _final_line(process, 0.2 if self.router_lost else 5.0) for name, process in self.agents.items()}
        if not self.router_lost:
            _await_trace(recorder, finals)
        return finals

    def stop(self) -> None:
        for process in reversed(self.processes):
            process.stop(0.5 if self.router_lost else 5.0)  # without a router nothing is left to close cleanly


def run(scenario_path: str, agents: int | None = None, seed: int | None = None, out: str = "out",
        connect: str | None = None, config_file: str | None = None, mode: str | None = None,
        start_delays: dict[str, float] | None = None, reverse: bool = False, casebase: str | None = None,
        rerun: str = "off", session_id: str | None = None) -> int:
    """Run one negotiation. ``start_delays`` (seconds per camera) and ``reverse`` start order exist to show
    that neither changes the outcome; ``rerun`` is off, save (OUT/negotiation.rrd) or spawn (a live viewer);
    ``session_id`` fixes the session id (default: a fresh one), for cameras joining by hand."""
    scenario = load_scenario(scenario_path, agents=agents, seed=seed, mode=mode)
    if scenario.spec.task == "search":
        from agents.search_launch import run_search

        return run_search(scenario_path, scenario, agents, seed, out, connect, config_file, session_id, rerun)
    problem = build_problem(scenario)  # every input problem surfaces here, before any process starts
    session_id = session_id or f"{scenario.name}-{uuid.uuid4().hex[:8]}"
    casebase = casebase if casebase is not None else str(Path(out) / "casebase")
    launch = _Launch(scenario_path, scenario, session_id, _common_args(agents, seed, mode), casebase, output_logs(out))
    try:
        live_view = LiveView(problem, session_id) if rerun == "spawn" else None
        finals, messages, joiners = launch.run_session(connect, config_file, Progress(problem), live_view, reverse,
                                                       start_delays)
    except InfrastructureError as error:
        print(f"vantage: infrastructure failure: {error}", file=sys.stderr)
        return EXIT_INFRA
    finally:
        launch.stop()
    problem.scenario = scenario = scenario.model_copy(update={"cameras": joiners.cameras(scenario)})
    pids = {name: p.pid for name, p in launch.agents.items()} | {j: r.pid for j, r in joiners.records.items()}
    # the survivors converged: every agent that did not fail reached its final position
    survivors = [f for f in finals.values() if f is not None]
    converged = bool(survivors) and all(f["status"] == "final" for f in survivors)
    result = _result(problem, scenario, pids, finals, messages, converged, time.monotonic() - launch.started)
    result["run"] = {"scenario_file": str(Path(scenario_path).resolve()), "agents_override": agents}
    write_trace(Path(out) / "trace.jsonl", messages)
    write_json(Path(out) / "result.json", result)
    if launch.router_lost:
        return EXIT_INFRA
    if rerun == "save":
        try:
            save_recording(problem, messages, Path(out) / "negotiation.rrd", session_id)
        except Exception as error:  # the result is written; a viewer problem is only a warning
            warn(error)
    return EXIT_OK if converged else EXIT_UNCONVERGED


def output_logs(out: str) -> Path:
    """OUT/logs, where every process's own lines go (LOST, JOINED, PAIR, ...), for a look afterwards."""
    logs = Path(out) / "logs"
    try:
        logs.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(out, "--out", f"cannot create the output directory: {error.strerror}") from None
    return logs


def _ready(process: ChildProcess, timeout_s: float) -> None:
    try:
        process.wait_ready(timeout_s)
    except (TimeoutError, RuntimeError) as error:
        raise InfrastructureError(str(error)) from None


def _final_line(process: ChildProcess, timeout_s: float) -> dict | None:
    try:
        return json.loads(process.wait_for("FINAL ", timeout_s)[len("FINAL "):])
    except (TimeoutError, RuntimeError, ValueError):
        return None


def _await_trace(recorder: TraceRecorder, finals: dict, timeout_s: float = 3.0) -> None:
    """Wait until the recorder holds every message the agents say they sent (bounded)."""
    expected = sum(f.get("sent", 0) for f in finals.values() if f)
    deadline = time.monotonic() + timeout_s
    while len(recorder.snapshot()) < expected and time.monotonic() < deadline:
        time.sleep(0.02)


def _result(problem, scenario, pids, finals, messages, converged, elapsed) -> dict:
    # a camera that failed (no final report: killed, hung) inspects nothing: it counts for no coverage
    placements = {camera.id: Placement(camera.id, tuple(final["position"]), final["target"])
                  for camera in scenario.cameras if (final := finals.get(camera.id)) is not None}
    report = evaluate(problem, list(placements.values()))
    by_type, by_agent = counts(messages)
    evaluated = {agent["id"]: agent for agent in report["agents"]}
    agents = []
    for camera in scenario.cameras:
        final = finals.get(camera.id)
        entry = {"id": camera.id, "pid": pids[camera.id],
                 "status": final["status"] if final else "failed"}
        if camera.id in evaluated:
            e = evaluated[camera.id]
            entry |= {"position": e["position"], "target": e["target"], "look_at": e["look_at"],
                      "utility": e["utility"], "adjusted_utility": e["adjusted_utility"]}
        entry["messages_sent"] = dict(sorted(by_agent.get(camera.id, {}).items()))
        if final is not None:
            entry["messages_dropped"] = final.get("dropped", {})
        agents.append(entry)
    rounds = max((m["round"] for m in messages), default=0)
    return {"scenario": scenario.name, "seed": scenario.seed, "utility_mode": scenario.utility.mode,
            "converged": converged, "rounds": rounds, "negotiation_time_s": round(elapsed, 3), "agents": agents,
            "global_utility": report["global_utility"], "coverage": report["coverage"],
            "messages": {"total": len(messages), "by_type": dict(sorted(by_type.items())),
                         "liveness": liveness_messages(messages), "dropped": _dropped_totals(finals)}}


def _dropped_totals(finals: dict) -> dict[str, int]:
    """Messages the agents dropped (malformed, foreign, oversize, duplicate, unknown sender), summed."""
    totals: dict[str, int] = {}
    for final in finals.values():
        for reason, count in (final or {}).get("dropped", {}).items():
            totals[reason] = totals.get(reason, 0) + count
    return dict(sorted(totals.items()))
