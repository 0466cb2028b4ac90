"""``vantage run --stay``: the launcher of a living session. Its agents linger after convergence and
report again (a FINAL line) whenever the arrangement changes; the launcher writes result.json again
for every new arrangement, once the session is at rest, until ``vantage stop``, SIGINT or SIGTERM."""
from __future__ import annotations

import json
import queue
import sys
import time
from collections.abc import Callable

from launch.process import ChildProcess

SETTLE_S = 1.0
"""Seconds without a new report or message after which a changed arrangement counts as the new one."""


class LatestReports:
    """Each agent's latest FINAL report, read from its stdout as the lines come, without waiting."""

    def __init__(self, processes: dict[str, ChildProcess]):
        self.processes = processes
        self.latest: dict[str, dict] = {}
        self.ended: set[str] = set()
        """Agents whose stdout has ended: their processes are gone, and their poses with them."""

    def poll(self) -> bool:
        """Take every line that has arrived; whether some agent reported anew or ended."""
        changed = False
        for name, process in self.processes.items():
            while True:
                try:
                    line = process.lines.get_nowait()
                except queue.Empty:
                    break
                if line is None:  # its stdout ended: nothing more from it, and the None stays for others to see
                    process.lines.put(None)
                    changed |= name not in self.ended
                    self.ended.add(name)
                    break
                if line.startswith("FINAL "):
                    try:
                        self.latest[name] = json.loads(line[len("FINAL "):])
                    except ValueError:
                        continue
                    changed = True
        return changed

    def all_in(self) -> bool:
        """Whether every agent has reported at least once (or its process has ended without)."""
        return all(name in self.latest or process.popen.poll() is not None for name, process in self.processes.items())

    def finals(self, living: bool = False) -> dict[str, dict | None]:
        """Each agent's latest report (None: none yet; ``living``: also for an agent that has ended, whose
        camera holds no place in the session any more)."""
        return {name: None if living and name in self.ended else self.latest.get(name) for name in self.processes}


def follow(reports: LatestReports, messages: Callable[[], list], stop_asked: Callable[[], bool],
           ended: Callable[[], bool], on_arrangement: Callable[[], None]) -> None:
    """Until a stop is asked for or ``ended()`` (the agents are gone, the router lost): whenever agents
    report anew, wait until the session is at rest (SETTLE_S without a new report or message) and call
    ``on_arrangement``."""
    changed, since, count = False, time.monotonic(), len(messages())
    while not stop_asked() and not ended():
        now = time.monotonic()
        if reports.poll():
            changed, since = True, now
        if len(messages()) != count:
            count, since = len(messages()), now
        if changed and now - since >= SETTLE_S:
            changed = False
            on_arrangement()
        time.sleep(0.05)


def say_staying(session_id: str, endpoint: str) -> None:
    print(f"vantage: the session stays; `vantage stop --session {session_id} --connect {endpoint}` "
          f"(or Ctrl-C) ends it", file=sys.stderr, flush=True)
