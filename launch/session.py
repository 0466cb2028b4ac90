"""The processes of one session (router, scene server, one agent per camera), started, watched and
stopped here whatever happens (exit 4 if one of them fails to come up), and what they report."""
from __future__ import annotations

import fnmatch
import json
import logging
import os
import signal
import time
import uuid
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from launch.living import LatestReports, SessionEvents, follow, say_staying
from launch.process import ChildProcess, ensure_bytecode, stop_all, vantage_command
from launch.process_faults import ProcessFaults
from launch.recorder import TraceRecorder
from launch.relay import Relay
from launch.roster import Roster
from launch.status_line import ProgressLine
from launch.template import AgentTemplate
from protocol import keys
from protocol.faults import RELAY_CONTROL_ENV
from protocol.transport import ROUTER_GONE, RouterWatch, any_port, client_config, lease_for, open_session
from scene.errors import InputError
from scene.event_feed import RevisionWatch

log = logging.getLogger(__name__)

STARTUP_S = 300.0
STARTING_AT_ONCE = 2 * len(os.sched_getaffinity(0))
"""Agents loading their tables at one time: each takes ~0.4 s of CPU to be ready, and 256 started at once
on 2 cores left the scene server they ask a 1/100th share of the CPU (their queries timed out after 30 s);
more at once than twice the cores only makes each take longer."""


class InfrastructureError(Exception):
    """A process of the run could not be started or died unexpectedly."""


@dataclass(frozen=True)
class RunOptions:
    """What ``vantage run`` was asked for beside the scenario file.

    ``agents``, ``seed``, ``mode`` and ``protocol`` override the file (every process gets the same overrides);
    ``connect`` names an existing router; ``rerun`` is off, save, spawn or serve (on ``bind``,
    ``web_port`` and ``grpc_port``, 0: free ones); ``session_id`` fixes the
    session id (default: a fresh one), for cameras joining by hand. ``cameras``: the ids (or fnmatch
    patterns) of the cameras whose agents this launcher starts, None: all; the scenario's others are
    started elsewhere (other hosts, their own routers) and reported from the bus. ``start_delays``
    (seconds per camera) and ``reverse`` start order exist to show that neither changes the outcome."""

    agents: int | None = None
    seed: int | None = None
    mode: str | None = None
    protocol: str | None = None
    out: str = "out"
    connect: str | None = None
    config_file: str | None = None
    secure: str | None = None
    casebase: str | None = None
    rerun: str = "off"
    bind: str = "127.0.0.1"
    """Where ``rerun`` serve's web viewer and gRPC proxy listen."""
    web_port: int = 0
    grpc_port: int = 0
    session_id: str | None = None
    cameras: tuple[str, ...] | None = None
    ros2: bool = False
    """Publish the final arrangement as ROS 2 messages on the router (``connect``) once result.json is written."""
    stay: bool = False
    """A living session: the agents linger after convergence, following the session, and result.json is
    written again at every new arrangement, until ``vantage stop``, SIGINT or SIGTERM."""
    end_after_events: bool = False
    """A scenario's ``events:`` without ``--stay``: living until the arrangement after its last event."""
    start_delays: dict[str, float] = field(default_factory=dict)
    reverse: bool = False

    def __post_init__(self) -> None:
        # a path is the caller's, relative to where the caller is; children are given it absolute
        for name in ("out", "config_file", "secure", "casebase"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, os.path.abspath(getattr(self, name)))

    def transport(self) -> list[str]:
        """How every child reaches the bus: the user's Zenoh config, or the secure session's directory (each
        child takes its own certificate from it)."""
        if self.secure is not None:
            return ["--secure", self.secure]
        return [] if self.config_file is None else ["--zenoh-config", self.config_file]

    def launcher_config(self) -> str | None:
        """The launcher's own Zenoh config file (its certificate's, in a secure session)."""
        if self.secure is None:
            return self.config_file
        from launch.secure import config_path

        return config_path(self.secure, "launcher")

    def overrides(self) -> list[str]:
        """The override flags of every child process."""
        extra = [] if self.mode is None else ["--mode", self.mode]
        if self.protocol is not None:
            extra += ["--protocol", self.protocol]
        if self.agents is not None:
            extra += ["--agents", str(self.agents)]
        if self.seed is not None:
            extra += ["--seed", str(self.seed)]
        return extra

    def run_record(self, scenario_path: str) -> dict:
        """result.json's ``run``: enough for ``vantage replay`` to rebuild the run from its trace."""
        return {"scenario_file": str(Path(scenario_path).resolve()), "agents_override": self.agents}


class Session:
    """The processes of one run (all stopped at the end, whatever happens) and what the run learned."""

    def __init__(self, scenario_path: str, scenario, options: RunOptions):
        self.scenario_path, self.scenario, self.options = scenario_path, scenario, options
        self.session_id = options.session_id or f"{scenario.name}-{uuid.uuid4().hex[:8]}"
        self.extra = options.overrides()
        self.transport = options.transport()
        self.casebase = options.casebase if options.casebase is not None else str(Path(options.out) / "casebase")
        self.logs = output_logs(options.out)
        self.negotiation = scenario.spec.negotiation
        self.here = here(scenario, options.cameras)
        """The cameras whose agents this launcher starts; the others are started elsewhere."""
        self.processes: list[ChildProcess] = []
        self.agents: dict[str, ChildProcess] = {}
        self.servers: list[ChildProcess] = []
        self.relays: dict[str, Relay] = {}
        self.template: AgentTemplate | None = None
        self._template_up = False
        self.launched: dict[str, zenoh.LivelinessToken] = {}
        """agent -> the token saying its process lives (held until the process has exited); "" -> the
        launcher's own token, held as long as it holds any."""
        """agent -> the relay its link to the router goes through (partition faults)."""
        self.reports: LatestReports | None = None
        """A living session's agents' latest reports (``stay``), read as they come."""
        self.revisions: RevisionWatch | None = None
        """A living session's scene revisions, as the scene server announces them."""
        self.events: SessionEvents | None = None
        self.router_lost = False
        self.began = time.monotonic()
        self.started = self.began
        """When the negotiation began: every agent was ready."""

    def _start(self, command: list[str], name: str, template: AgentTemplate | None = None) -> ChildProcess:
        # an agent whose link a partition cuts asks its relay for the cut itself
        env = {RELAY_CONTROL_ENV: self.relays[name].control} if name in self.relays else None
        try:
            process = ChildProcess(command, name, env=env, log=self.logs / f"{name}.log", template=template)
        except RuntimeError as error:  # the template died: this agent and the next are exec'd
            self._without_template(error)
            process = ChildProcess(command, name, env=env, log=self.logs / f"{name}.log")
        self.processes.append(process)
        return process

    def start_template(self) -> None:
        """The agent template, started first: its imports run while the router starts. It forks the scene
        server too, which imports its geometry (trimesh, scipy) itself, after the fork: the agents forked
        later stay lean. Vantage's bytecode is written first, for it and for processes exec'd if it fails."""
        ensure_bytecode()
        if not AgentTemplate.SUPPORTED:
            return
        preload = "agents.search_agent" if self.scenario.spec.task == "search" else "agents.camera_agent"
        self.template = AgentTemplate([preload], log=self.logs / "agent-template.log")
        self.processes.append(self.template.process)

    def _template_ready(self) -> None:
        """Wait until the template has imported (once); if it cannot, warn and start processes by exec."""
        if self.template is not None and not self._template_up:
            try:
                self.template.process.wait_ready(STARTUP_S)
                self._template_up = True
            except (TimeoutError, RuntimeError) as error:
                self._without_template(error)

    def _without_template(self, error: Exception) -> None:
        log.warning("%s; starting the agents by exec", error)
        self.template = None

    def start_bus(self) -> str:
        """The run's router, on a port the OS gives; its endpoint."""
        listen = any_port(scheme="tls" if self.options.secure else "tcp")
        bus = self._start(vantage_command("bus", "--listen", listen, "--lease-s",
                                          str(lease_for(self.negotiation.liveness_timeout_s)), *self.transport), "bus")
        return _ready(bus, 30).split()[2]

    def _server_command(self, connect: str) -> list[str]:
        return vantage_command("scene-server", self.scenario_path, "--connect", connect, "--session", self.session_id,
                               *self.extra, *self.transport, *(("--stay",) if self.options.stay else ()))

    def start_scene_server(self, connect: str) -> None:
        self.connect = connect
        self._template_ready()
        self.servers.append(self._start(self._server_command(connect), "scene-server", self.template))
        _ready(self.servers[0], STARTUP_S)

    def restart_scene_server(self) -> None:
        # not waited for (the old one is reaped at the end): running agents hold their tables
        self.servers[-1].signal(signal.SIGTERM)
        self.servers.append(self._start(self._server_command(self.connect), f"scene-server-{len(self.servers) + 1}",
                                        self.template))

    def start_agents(self, session: zenoh.Session, reverse: bool, start_delays: dict[str, float]) -> None:
        """Start one agent process per camera. From spawn until it has exited the launcher holds a
        ``launched`` token for each, so that round 0 waits for them however long a loaded machine takes
        to start them, and a peer that cannot be heard for a while is waited for, not dropped."""
        self._template_ready()
        liveliness = session.liveliness()
        for camera in self.here:
            self.launched[camera.id] = liveliness.declare_token(keys.launched(self.session_id, camera.id))
        self.launched[""] = liveliness.declare_token(keys.launcher(self.session_id))
        starting: deque[ChildProcess] = deque()
        progress, ready = ProgressLine(f"starting {len(self.here)} agents"), 0
        for camera in reversed(self.here) if reverse else self.here:
            time.sleep(start_delays.get(camera.id, 0.0))
            if len(starting) >= STARTING_AT_ONCE:
                _ready(starting.popleft(), STARTUP_S)
                ready += 1
                progress(ready, len(self.here))
            self.agents[camera.id] = self._start(self._agent_command(camera.id), camera.id, self.template)
            starting.append(self.agents[camera.id])
        for process in starting:
            _ready(process, STARTUP_S)
            ready += 1
            progress(ready, len(self.here))
        self.started = time.monotonic()
        if self.options.stay:
            self.reports = LatestReports(self.agents)

    def _agent_command(self, camera_id: str, join: bool = False) -> list[str]:
        return vantage_command("agent", "--scenario", self.scenario_path, "--id", camera_id, "--connect",
                               self._agent_endpoint(camera_id), "--session", self.session_id,
                               "--casebase", self.casebase, *self.extra, *self.transport,
                               *(() if self.options.stay else ("--exit-when-final",)), *(("--join",) if join else ()))

    def add_camera(self, like: str) -> str:
        """One more camera of ``like``'s entry, started into the running session (an add-camera event, not
        waited for: it reports like the others); its id. InputError if ``like`` is no camera."""
        from scene.camera_ids import next_camera_id

        name = next_camera_id(self.scenario, like, set(self.agents))
        self.launched[name] = self.bus.liveliness().declare_token(keys.launched(self.session_id, name))
        self.agents[name] = self._start(self._agent_command(name, join=True), name, self.template)
        self.recorder.admit(name)
        log.info("ADDED camera %s like %s", name, like)
        return name

    def stopped(self) -> frozenset[str]:
        """The agents of a living session whose processes ended well (exit 0): stopped on request."""
        if self.reports is None:
            return frozenset()
        return frozenset(name for name, p in self.agents.items() if p.popen.poll() == 0)

    def _release_exited(self) -> None:
        """Undeclare the ``launched`` token of every agent whose process has exited: it is gone for good."""
        if self.router_lost:
            return  # nobody to tell; the session's end drops the tokens
        for agent_id, token in list(self.launched.items()):
            process = self.agents.get(agent_id)
            if agent_id and (process is None or process.popen.poll() is not None):
                token.undeclare()
                del self.launched[agent_id]

    def _agent_endpoint(self, agent_id: str) -> str:
        """The router, or a relay to it for an agent whose link a ``partition`` fault cuts."""
        if any(f.kind == "partition" and f.agent == agent_id for f in self.scenario.spec.faults):
            self.relays[agent_id] = Relay(self.connect)
            return self.relays[agent_id].endpoint
        return self.connect

    def watch(self, session: zenoh.Session, recorder: TraceRecorder, roster: Roster, live_view, progress) -> None:
        """Until every agent has ended (its process exited; started elsewhere: it sent TERM or left):
        progress, the viewer, injected faults, the router."""
        router = RouterWatch(session, self.negotiation.liveness_timeout_s)
        faults = ProcessFaults(self.scenario.spec.faults, self.agents, self.restart_scene_server, self.relays)
        deadline = self.started + self.negotiation.timeout_s + 30.0
        try:
            self._watch_until(deadline, router, faults, recorder, roster, live_view, progress)
        finally:
            faults.close()

    def _watch_until(self, deadline, router, faults, recorder, roster, live_view, progress) -> None:
        while time.monotonic() < deadline:
            self._release_exited()
            live = [p for p in self.agents.values() if p.popen.poll() is None]
            messages = recorder.snapshot()
            progress.update(messages, len(live))
            if live_view is not None:
                live_view.feed(messages)
            if not live and roster.elsewhere_done(messages):
                return
            if self.reports is not None:
                self.reports.poll()
                if self.reports.all_in() and roster.elsewhere_done(messages):
                    return  # a living session's first arrangement: its agents linger
            faults.fire(max((m["round"] for m in messages), default=0), time.monotonic() - self.started)
            if not self.router_lost and router.lost(time.monotonic()):
                self.router_lost = True
                log.error("lost the router at %s; writing the best arrangement so far", self.connect)
                for process in live:  # they would wait out a lease first: a link may only be down a while
                    process.signal(ROUTER_GONE)
                # the agents noticed too, as long ago (the same timeout, checked as often), and report what
                # they hold as they stop: half a timeout is ample for their last lines
                deadline = min(deadline, time.monotonic() + self.negotiation.liveness_timeout_s / 2)
            time.sleep(0.05)

    def run_session(self, progress, live_view=None, on_arrangement=None,
                    on_idle=lambda: False) -> tuple[dict, list[dict], Roster]:
        """The bus (unless the options name one), the scene server and the agents, watched to the end:
        (each agent's final report, every message, the session's roster); raises InfrastructureError. A
        living session (``stay``) calls ``on_arrangement(finals, messages, roster)`` at its first arrangement
        and at every new one, ``on_idle()`` between (True: it made a scene revision, whose arrangement is
        written once the session is at rest), and ends when it is stopped."""
        self.start_template()
        connect = self.options.connect or self.start_bus()
        config = client_config(connect, lease_for(self.negotiation.liveness_timeout_s), self.options.launcher_config())
        with open_session(config, connect) as session:
            self.bus = session
            self.revisions = RevisionWatch(session, self.session_id) if self.options.stay else None
            recorder = self.recorder = TraceRecorder(session, self.session_id,
                                                     {camera.id for camera in self.scenario.cameras})
            elsewhere = frozenset(camera.id for camera in self.scenario.cameras) - {camera.id for camera in self.here}
            roster = Roster(session, self.session_id, self.scenario, recorder, elsewhere)
            self.start_scene_server(connect)
            try:
                self.start_agents(session, self.options.reverse, self.options.start_delays)
                self.watch(session, recorder, roster, live_view, progress)
                finals = self.finals(recorder) | roster.finals(recorder.snapshot())
                if self.reports is not None and on_arrangement is not None and not self.router_lost:
                    on_arrangement(finals, recorder.snapshot(), roster)
                    finals = self._follow(session, recorder, roster, on_arrangement, on_idle, live_view)
            finally:
                if not self.router_lost:  # without a router an undeclaration waits for nothing; the session's end drops them
                    for token in self.launched.values():
                        token.undeclare()
                self.launched.clear()
            messages = recorder.snapshot()
            progress.update(messages, 0, final=True)
            recorder.close()
            roster.close()
            if self.revisions is not None:
                self.revisions.close()
        if live_view is not None:
            live_view.feed(messages)
            live_view.finish()
        return finals, messages, roster

    def _follow(self, session: zenoh.Session, recorder: TraceRecorder, roster: Roster, on_arrangement, on_idle,
                live_view=None) -> dict:
        """A living session after its first arrangement: every new one to ``on_arrangement`` (and the
        viewer), until ``vantage stop`` (the agents hear it too and end), every agent gone, or the router
        lost; the latest reports."""
        from registry.arrangement import StopWatch

        stop = StopWatch(session, self.session_id)
        router = RouterWatch(session, self.negotiation.liveness_timeout_s)
        self.events = SessionEvents(session, self.session_id, list(self.scenario.spec.events), self.add_camera)
        done, told_ended = False, set()

        last = roster.finals(recorder.snapshot()) | self.reports.finals()

        def newest() -> int:
            """The newest scene revision heard of: announced, made by an event sent here, or taken."""
            return max(self.revisions.newest() if self.revisions is not None else 0, self.events.revision,
                       max(self.reports.taken.values(), default=0))

        rested = newest()
        """The newest revision when the last arrangement was written."""

        def at_rest() -> bool:
            """Every camera says it took a scene revision newer than the last arrangement's, and stays."""
            return newest() > rested and self.reports.took(newest())

        def untaken() -> bool:
            """A scene revision newer than the last arrangement's that some camera has not taken yet."""
            return newest() > rested and not self.reports.took(newest())

        def arrangement() -> bool:
            nonlocal last, done, rested
            rested = newest()
            messages = recorder.snapshot()
            if live_view is not None:
                live_view.feed(messages)
            # the launcher's own agents' reports win: a camera it added is a joiner to the roster too
            last = roster.finals(messages) | self.reports.finals(living=True)
            for name in sorted(self.reports.ended - told_ended):
                self.events.since_last.append(f"camera {name} left (exit {self.agents[name].popen.poll()})")
            told_ended.update(self.reports.ended)
            on_arrangement(last, messages, roster)
            fired = self.events.next_scenario_event()
            done = not fired and self.options.end_after_events
            return fired

        def ended() -> bool:
            # an agent that has ended is gone for good: its neighbours drop it (and cover what it inspected)
            # once its launched token goes, as in the negotiation
            self._release_exited()
            self.router_lost = self.router_lost or router.lost(time.monotonic())
            return self.router_lost or all(p.popen.poll() is not None for p in self.agents.values())
        try:
            # said inside: a signal from whoever read it (the line says how to end the session) ends it well
            if not self.options.end_after_events:
                say_staying(self.session_id, self.connect)
            follow(self.reports, recorder.snapshot, lambda: stop.asked.is_set() or done, ended, arrangement,
                   self.events.every, pending=self.events.next_scenario_event(), revised=on_idle, at_rest=at_rest,
                   untaken=untaken)
        except (KeyboardInterrupt, SystemExit):  # SIGINT, or SIGTERM (exit_on_sigterm): the session's end
            log.info("the living session %s ends: the launcher was signalled", self.session_id)
        finally:
            stop.close()
            self.events.close()
        return last

    def finals(self, recorder: TraceRecorder) -> dict[str, dict | None]:
        """Each agent's FINAL report (None: it failed), once the trace holds what they say they sent."""
        if self.reports is not None:
            finals = self.reports.finals()
            _await_trace(recorder, finals)
            return finals
        finals = {name: _final_line(process, 0.2 if self.router_lost else 5.0) for name, process in self.agents.items()}
        if not self.router_lost:
            _await_trace(recorder, finals)
        return finals

    def stop(self) -> None:
        # agents first: they leave while the router and scene server still answer; without a router
        # nothing is left to close cleanly
        timeout_s = 0.5 if self.router_lost else 5.0
        stop_all(list(self.agents.values()), timeout_s)
        stop_all([p for p in reversed(self.processes) if p not in self.agents.values()], timeout_s)
        for relay in self.relays.values():
            relay.close()


def here(scenario, patterns: tuple[str, ...] | None) -> tuple:
    """The scenario's cameras whose ids match one of ``patterns`` (fnmatch), all of them for None;
    InputError for a pattern that matches none (a typo would leave a camera nobody starts)."""
    if patterns is None:
        return tuple(scenario.cameras)
    for pattern in patterns:
        if not any(fnmatch.fnmatchcase(camera.id, pattern) for camera in scenario.cameras):
            raise InputError(scenario.path, "--cameras", f"{pattern!r} matches no camera of the scenario "
                                                         f"(ids: {', '.join(c.id for c in scenario.cameras[:4])}, ...)")
    return tuple(c for c in scenario.cameras if any(fnmatch.fnmatchcase(c.id, p) for p in patterns))


def output_logs(out: str) -> Path:
    """OUT/logs, where every process's own lines go (LOST, JOINED, PAIR, ...), for a look afterwards."""
    logs = Path(out) / "logs"
    try:
        logs.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise InputError(out, "--out", f"cannot create the output directory: {error.strerror}") from None
    return logs


def _ready(process: ChildProcess, timeout_s: float) -> str:
    """Its READY line; InfrastructureError if it exits first or takes longer than ``timeout_s``."""
    try:
        return process.wait_ready(timeout_s)
    except (TimeoutError, RuntimeError) as error:
        raise InfrastructureError(str(error)) from None


def _final_line(process: ChildProcess, timeout_s: float) -> dict | None:
    """The agent's FINAL report, with the id of the case it then stored (its STORED line, which it
    prints after FINAL if its case base could be written)."""
    try:
        final = json.loads(process.wait_for("FINAL ", timeout_s)[len("FINAL "):])
    except (TimeoutError, RuntimeError, ValueError):
        return None
    # only an agent that ended final learns: waiting for the others' STORED meant waiting for each one's exit
    if isinstance(final, dict) and final.get("status") == "final" and isinstance(final.get("cases"), dict):
        try:
            final["cases"]["stored"] = json.loads(process.wait_for("STORED ", timeout_s)[len("STORED "):])["case"]
        except (TimeoutError, RuntimeError, ValueError, KeyError, TypeError):
            pass  # nothing stored: the run's result stands without it
    return final


def _await_trace(recorder: TraceRecorder, finals: dict, timeout_s: float = 3.0) -> None:
    """Wait until the recorder holds every message the agents say they sent (bounded)."""
    expected = sum(f.get("sent", 0) for f in finals.values() if f)
    deadline = time.monotonic() + timeout_s
    while len(recorder.snapshot()) < expected and time.monotonic() < deadline:
        time.sleep(0.02)
