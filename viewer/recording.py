"""Where a negotiation's recording goes: a saved ``.rrd`` file, or a live viewer.

The viewer is a spectator: whatever goes wrong here becomes one warning on
stderr and the run carries on without it (agents are separate processes and
never wait for it). A saved recording is built from the ordered trace at the
end of the run, exactly as ``vantage replay`` builds it from ``trace.jsonl``.
"""
from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import rerun as rr

from protocol.trace import marked
from scene.output import writes_through
from scene.problem import Problem
from viewer.failure import warn
from viewer.negotiation import NegotiationLog

APPLICATION_ID = "vantage"
MODES = ("off", "save", "spawn")


def _viewer_on_path() -> None:
    """rerun-sdk installs the viewer beside this interpreter; find it there when the venv is not activated."""
    beside = Path(sys.executable).parent
    if shutil.which("rerun") is None and (beside / "rerun").exists():
        os.environ["PATH"] = f"{beside}{os.pathsep}{os.environ.get('PATH', '')}"


def _saved(path: str | Path, recording_id: str, fill):
    """Write a recording to ``path``, complete or not at all; ``fill(stream)`` logs everything."""
    path = Path(path)
    stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    if writes_through(path):  # e.g. /dev/null: written into, never replaced
        stream.save(path)
        log = fill(stream)
        stream.flush()
        stream.disconnect()
        return log
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.partial")
    try:
        stream.save(partial)
        log = fill(stream)
        stream.flush()
        stream.disconnect()
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return log


def save_recording(problem: Problem, messages: list[dict], path: str | Path, recording_id: str,
                   revisions: list[dict] = ()) -> NegotiationLog:
    """Write the recording of a finished negotiation (``revisions``: a living session's arrangements, as
    result.json has them, marked on the timeline where they came); the file appears complete or not at all."""
    pairs, after = marked(messages, revisions)

    def fill(stream: rr.RecordingStream) -> NegotiationLog:
        log = NegotiationLog(problem, stream)
        log.log_scene()
        for before, message in pairs:
            if before:
                log.revised(problem, before)
            log.add(message)
        log.finish()
        if after:
            log.revised(problem, after)
        return log

    return _saved(path, recording_id, fill)


def _search_fill(scenario, messages: list[dict]):
    from viewer.search import SearchLog

    def fill(stream: rr.RecordingStream) -> None:
        log = SearchLog(scenario, stream)
        log.log_room()
        log.log(messages)

    return fill


def save_search_recording(scenario, messages: list[dict], path: str | Path, recording_id: str) -> None:
    """Write the recording of a finished search (viewer/search.py), complete or not at all."""
    _saved(path, recording_id, _search_fill(scenario, messages))


def spawn_search_recording(scenario, messages: list[dict], recording_id: str) -> None:
    """Show a finished search in a spawned viewer."""
    _check_display()
    stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    _viewer_on_path()
    stream.spawn()
    _search_fill(scenario, messages)(stream)
    stream.flush()
    stream.disconnect()


def _check_display() -> None:
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise RuntimeError("no display to open a viewer on (DISPLAY is not set): use --rerun save")


class LiveView:
    """Streams a running negotiation to a spawned rerun viewer, or to a served one (``grpc_url``: its
    gRPC proxy, launch/served_viewer.py), messages in arrival order."""

    def __init__(self, problem: Problem, recording_id: str, grpc_url: str | None = None):
        self._log: NegotiationLog | None = None
        self._fed = 0
        try:
            stream = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
            if grpc_url is not None:
                stream.connect_grpc(grpc_url)
            else:
                _check_display()
                _viewer_on_path()
                stream.spawn()
            self._log = NegotiationLog(problem, stream)
            self._log.log_scene()
        except Exception as error:  # a viewer problem must never stop the run
            self._disable(error)

    def feed(self, messages: list[dict]) -> None:
        """``messages`` is the recorder's growing arrival-order list; only the new tail is logged."""
        if self._log is None:
            return
        try:
            for message in messages[self._fed:]:
                self._log.add(message)
            self._fed = len(messages)
        except Exception as error:
            self._disable(error)

    def revised(self, problem: Problem, lines: list[str]) -> None:
        """A living session's new arrangement, its events and scene revision (viewer/negotiation.py)."""
        if self._log is None:
            return
        try:
            self._log.revised(problem, lines)
        except Exception as error:
            self._disable(error)

    def finish(self) -> None:
        if self._log is None:
            return
        try:
            self._log.finish()
            self._log.stream.flush()
            self._log.stream.disconnect()  # the viewer keeps what it got
        except Exception as error:
            self._disable(error)

    def _disable(self, error: Exception) -> None:
        warn(error)
        self._log = None
