"""``vantage run --stay``: the launcher of a living session. Its agents linger after convergence and
report again (a FINAL line) whenever the arrangement changes; the launcher writes result.json again
for every new arrangement, once the session is at rest, until ``vantage stop``, SIGINT or SIGTERM."""
from __future__ import annotations

import json
import logging
import queue
import sys
import time
from collections.abc import Callable

from launch.process import ChildProcess

log = logging.getLogger(__name__)

SETTLE_S = 0.5
"""Seconds without a new report, message or BUSY line after which a changed arrangement counts as the new
one, if no agent has a re-entry deferred (it says BUSY, and reports when it has reconsidered: a deferral
longer than this window wrote an arrangement of cameras about to move). At 1 s, half the time from a
64-camera plant's event to its arrangement was this wait."""


QUIET_S = 0.1
"""The window when the agents say they are at rest (every one took the latest scene revision and stays,
none deferred a re-entry) and no message was sent since the session was last at rest: nobody can stir,
and the window only lets a last report's line arrive. A moved fixture of a 64-camera plant: its arrangement
0.4 s sooner."""


class LatestReports:
    """Each agent's latest FINAL report, read from its stdout as the lines come, without waiting."""

    def __init__(self, processes: dict[str, ChildProcess]):
        self.processes = processes
        self.latest: dict[str, dict] = {}
        self.ended: set[str] = set()
        """Agents whose stdout has ended: their processes are gone, and their poses with them."""
        self.stirred = False
        """Some agent said it is busy (a BUSY line: a re-entry it deferred) since :meth:`poll` last said."""
        self.taken: dict[str, int] = {}
        """agent -> the latest scene revision it said it took (a FINAL of it, or a TOOK line: nothing it holds
        changed)."""
        self.deferring: set[str] = set()
        """Agents that said BUSY and have not reported since: a deferred re-entry is pending."""

    def poll(self) -> bool:
        """Take every line that has arrived; whether some agent reported anew or ended."""
        changed = False
        self.stirred = False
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
                if line.startswith("BUSY "):
                    self.stirred = True
                    self.deferring.add(name)
                elif line.startswith("TOOK "):
                    self._took(name, _revision_of(line[len("TOOK "):]))
                elif line.startswith("FINAL "):
                    try:
                        self.latest[name] = json.loads(line[len("FINAL "):])
                    except ValueError:
                        continue
                    self.deferring.discard(name)
                    self._took(name, int(self.latest[name].get("revision", 0)))
                    changed = True
        return changed

    def _took(self, name: str, revision: int) -> None:
        self.taken[name] = max(self.taken.get(name, 0), revision)

    def deferred(self) -> bool:
        """Whether an agent still running has a re-entry deferred: it will stir, the session is not at rest."""
        return any(name not in self.ended and self.processes[name].popen.poll() is None for name in self.deferring)

    def took(self, revision: int) -> bool:
        """Whether every agent still running has taken scene revision ``revision`` (or a later one) and
        stays where it reported, with no re-entry deferred."""
        return not self.deferred() and all(self.taken.get(name, 0) >= revision and name in self.latest
                                          for name, process in self.processes.items()
                                          if name not in self.ended and process.popen.poll() is None)

    def all_in(self) -> bool:
        """Whether every agent has reported at least once (or its process has ended without)."""
        return all(name in self.latest or process.popen.poll() is not None for name, process in self.processes.items())

    def finals(self, living: bool = False) -> dict[str, dict | None]:
        """Each agent's latest report (None: none yet; ``living``: also for an agent that has ended, whose
        camera holds no place in the session any more)."""
        return {name: None if living and name in self.ended else self.latest.get(name) for name in self.processes}


def _revision_of(text: str) -> int:
    try:
        return int(json.loads(text)["revision"])
    except (ValueError, KeyError, TypeError):
        return 0


def follow(reports: LatestReports, messages: Callable[[], list], stop_asked: Callable[[], bool],
           ended: Callable[[], bool], on_arrangement: Callable[[], bool], every: Callable[[], bool],
           pending: bool = False, revised: Callable[[], bool] = lambda: False,
           at_rest: Callable[[], bool] = lambda: False, untaken: Callable[[], bool] = lambda: False) -> None:
    """Until a stop is asked for or ``ended()`` (the agents are gone, the router lost): whenever agents
    report anew, wait until the session is at rest (SETTLE_S without a new report, message or BUSY line)
    and call ``on_arrangement``. ``every()`` runs each turn (requests to the launcher). ``every`` and
    ``on_arrangement`` return whether they changed the session (an event sent): its next arrangement is
    then awaited, whatever the agents say; ``pending``: so it is from the start. ``revised()``, each
    turn: whether the launcher has made a scene revision, whose arrangement is then written once the
    session is at rest (the agents' rest: the window goes on). ``at_rest()``: whether the agents say they
    are at rest in a new scene revision, which, if no message was sent since the session was last at rest,
    ends the window after QUIET_S instead of SETTLE_S; ``untaken()``: whether some agent has not taken the
    newest revision yet (nothing is written before it has: the quiet before its notice is no rest)."""
    changed, since, count = pending, time.monotonic(), len(messages())
    quiet = count
    """The messages when the session was last at rest, unchanged: what came since stirs it."""
    while not stop_asked() and not ended():
        now = time.monotonic()
        if not changed:
            quiet = len(messages())
        if reports.poll():
            changed, since = True, now
        if reports.stirred or len(messages()) != count:
            count, since = len(messages()), now
        if every():
            changed, since = True, now
        changed |= revised()
        if changed and not reports.deferred() and not untaken() and (now - since >= SETTLE_S
                                                    or (now - since >= QUIET_S and count == quiet and at_rest())):
            changed = on_arrangement()
            since = time.monotonic()
        time.sleep(0.05)


def say_staying(session_id: str, endpoint: str) -> None:
    print(f"vantage: the session stays; `vantage stop --session {session_id} --connect {endpoint}` "
          f"(or Ctrl-C) ends it", file=sys.stderr, flush=True)


class SessionEvents:
    """What changes a living session from its launcher: the scenario's ``events:``, the next one each time
    the session is at rest (reproducible: no clock in a scenario), and ``add-camera`` requests from
    ``vantage event``; ``start_camera(like)`` starts one more camera and says its id."""

    def __init__(self, session, session_id: str, events: list, start_camera: Callable[[str], str],
                 timeout_s: float = 120.0):
        from launch.added_cameras import CameraRequests

        self.session, self.session_id, self.timeout_s = session, session_id, timeout_s
        self.pending = list(events)
        self.start_camera = start_camera
        self.requests = CameraRequests(session, session_id)
        self.revision = 0
        """The scene revision the last scene event this launcher sent made."""
        self.since_last: list[str] = []
        """What happened since the last arrangement was written (result.json's ``revisions[].events``)."""

    def next_scenario_event(self) -> bool:
        """At rest: fire the scenario's next event, if any is left; whether one was."""
        if not self.pending:
            return False
        self.fire(self.pending.pop(0))
        return True

    def fire(self, event) -> None:
        from registry.arrangement import request_stop
        from scene.event_feed import request_event
        from scene.events import AddCameraEvent, StopCameraEvent, describe_event

        log.info("EVENT %s", describe_event(event))
        if isinstance(event, StopCameraEvent):
            request_stop(self.session, self.session_id, event.camera)
            self.since_last.append(describe_event(event))
        elif isinstance(event, AddCameraEvent):
            self.since_last.append(f"add camera {self.start_camera(event.like)} like {event.like}")
        else:  # its revision's notice says it, for the launcher's result as for any other
            notice = request_event(self.session, self.session_id, event, self.timeout_s)
            if notice is not None and notice.problem is None:
                self.revision = notice.revision
            else:
                log.error("event %s not applied: %s", describe_event(event),
                          "no answer from the scene server" if notice is None else notice.problem)

    def every(self) -> bool:
        """Serve an add-camera request, if one came; whether a camera was started."""
        from scene.errors import InputError

        request = self.requests.take()
        if request is None:
            return False
        try:
            camera = self.start_camera(request.like)
        except InputError as error:
            self.requests.answer(request, problem=error.problem)
            return False
        self.since_last.append(f"add camera {camera} like {request.like}")
        self.requests.answer(request, camera=camera)
        return True

    def taken(self) -> list[str]:
        """What happened since the last arrangement, and from now on nothing."""
        taken, self.since_last = self.since_last, []
        return taken

    def close(self) -> None:
        self.requests.close()
