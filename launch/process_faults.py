"""Faults the launcher injects (scenario ``faults:``): SIGKILL of an agent process at a round or after
some seconds, and a restart of the scene server at a round. Message faults are the agents' own
(:mod:`protocol.faults`)."""
from __future__ import annotations

import signal
import sys
from collections.abc import Callable

from launch.process import ChildProcess


class ProcessFaults:
    """Fires each kill or restart fault once, when its round or time has come."""

    def __init__(self, faults: list, agents: dict[str, ChildProcess], restart_server: Callable[[], None]):
        self.pending = [f for f in faults if f.kind in ("kill", "restart-scene-server")]
        self.agents, self.restart_server = agents, restart_server
        self.killed: list[str] = []

    def fire(self, round_: int, elapsed_s: float) -> None:
        """``round_``: the highest round seen on the bus; ``elapsed_s``: since the negotiation began."""
        # kills first: a restart takes a while, and the round a kill waits for may be gone after it
        for fault in sorted(self.pending, key=lambda f: f.kind != "kill"):
            if not _due(fault, round_, elapsed_s):
                continue
            self.pending.remove(fault)
            if fault.kind == "kill":
                self._kill(fault.agent)
            else:
                print("vantage: fault: restarting the scene server", file=sys.stderr, flush=True)
                self.restart_server()

    def _kill(self, agent_id: str) -> None:
        process = self.agents.get(agent_id)
        if process is None or process.popen.poll() is not None:
            return
        print(f"vantage: fault: SIGKILL {agent_id} (pid {process.pid})", file=sys.stderr, flush=True)
        process.signal(signal.SIGKILL)
        self.killed.append(agent_id)


def _due(fault, round_: int, elapsed_s: float) -> bool:
    if getattr(fault, "after_s", None) is not None:
        return elapsed_s >= fault.after_s
    return round_ >= fault.round
