"""Faults the launcher injects (scenario ``faults:``): SIGKILL of an agent process, a cut of its link to
the router (launch/relay.py) or a pause of it (SIGSTOP, then SIGCONT) after some seconds, and a restart of
the scene server at a round. Message faults, and a kill, a cut or a pause at a round, are the agents' own
(:mod:`protocol.faults`, agents/base.py): the launcher, watching the bus, came too late when rounds were
quick; it resumes a paused agent once it sees it stopped."""
from __future__ import annotations

import logging
import signal
import time
from collections.abc import Callable
from pathlib import Path

from launch.process import ChildProcess
from launch.relay import Relay

log = logging.getLogger(__name__)


class ProcessFaults:
    """Fires each kill, pause, partition or restart fault once, when its round or time has come;
    resumes each paused agent, and restores each cut link, when its time is over."""

    def __init__(self, faults: list, agents: dict[str, ChildProcess], restart_server: Callable[[], None],
                 relays: dict[str, Relay] | None = None):
        # a kill, a cut or a pause at a round is the victim's own (agents/base.py): done as it begins the
        # round; a pause it gave itself is resumed here, once seen
        self.pending = [f for f in faults if f.kind == "restart-scene-server"
                        or (f.kind in ("kill", "partition", "pause") and f.after_s is not None)]
        self.stopping = {f.agent: f.seconds for f in faults if f.kind == "pause" and f.round is not None}
        """agent -> seconds: a pause at a round, which that agent gives itself, not seen yet."""
        self.agents, self.restart_server, self.relays = agents, restart_server, relays or {}
        self.killed: list[str] = []
        self.paused: dict[str, float] = {}
        """agent -> when to resume it (monotonic seconds)."""

    def fire(self, round_: int, elapsed_s: float) -> None:
        """``round_``: the highest round seen on the bus; ``elapsed_s``: since the negotiation began."""
        self._resume(time.monotonic())
        for agent_id, seconds in list(self.stopping.items()):
            process = self.agents.get(agent_id)
            if process is not None and _stopped(process.pid):
                log.info("fault: %s stopped itself; SIGCONT in %g s", agent_id, seconds)
                del self.stopping[agent_id]
                self.paused[agent_id] = time.monotonic() + seconds
        # kills first: a restart takes a while, and the round a kill waits for may be gone after it
        for fault in sorted(self.pending, key=lambda f: f.kind != "kill"):
            if not _due(fault, round_, elapsed_s):
                continue
            self.pending.remove(fault)
            if fault.kind == "kill":
                self._kill(fault.agent)
            elif fault.kind == "pause":
                self._pause(fault.agent, fault.seconds)
            elif fault.kind == "partition":
                log.info("fault: cutting the link of %s", fault.agent)
                self.relays[fault.agent].cut_for(fault.seconds)
            else:
                log.info("fault: restarting the scene server")
                self.restart_server()

    def _kill(self, agent_id: str) -> None:
        process = self.agents.get(agent_id)
        if process is None or process.popen.poll() is not None:
            return
        log.info("fault: SIGKILL %s (pid %d)", agent_id, process.pid)
        process.signal(signal.SIGKILL)
        self.killed.append(agent_id)


    def _pause(self, agent_id: str, seconds: float) -> None:
        process = self.agents.get(agent_id)
        if process is None or process.popen.poll() is not None:
            return
        log.info("fault: SIGSTOP %s (pid %d) for %g s", agent_id, process.pid, seconds)
        process.signal(signal.SIGSTOP)
        self.paused[agent_id] = time.monotonic() + seconds

    def _resume(self, now: float, everyone: bool = False) -> None:
        for agent_id, until in list(self.paused.items()):
            if everyone or now >= until:
                del self.paused[agent_id]
                if self.agents[agent_id].popen.poll() is None:
                    log.info("fault: SIGCONT %s", agent_id)
                    self.agents[agent_id].signal(signal.SIGCONT)

    def close(self) -> None:
        """Resume every agent still paused, restore every cut link: a stopped process, or one cut off,
        cannot be stopped cleanly."""
        self._resume(time.monotonic(), everyone=True)
        for relay in self.relays.values():
            relay.restore()


def _stopped(pid: int) -> bool:
    """Whether process ``pid`` is stopped (state T in /proc; False where there is no /proc)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[-1].split()[0] in ("T", "t")


def _due(fault, round_: int, elapsed_s: float) -> bool:
    if getattr(fault, "after_s", None) is not None:
        return elapsed_s >= fault.after_s
    return round_ >= fault.round
