"""Logging of every Vantage process: one logger per module (``logging.getLogger(__name__)``), written to
stderr; stdout is left to the lines a launcher reads (READY, FINAL, POSE, ROUTER-LOST, STORED), whose
form never changes.

The level is ``--log-level`` or else ``VANTAGE_LOG`` (debug, info, warning, error; default info for the
services a run starts, warning for a command a user runs); a run's children inherit it through the
environment. Zenoh's own log (Rust's tracing, which writes to the
process's fd 1) is routed to stderr too, at the matching level, unless ``RUST_LOG`` says otherwise.
"""
from __future__ import annotations

import logging
import os
import sys

LOG_ENV = "VANTAGE_LOG"
LEVELS = ("debug", "info", "warning", "error")
DEFAULT_LEVEL = "info"
ZENOH_LEVELS = {"debug": "info", "info": "warn", "warning": "warn", "error": "error"}
"""Zenoh's level for each of ours: its ``info`` says every session opened and closed, which a run of 64
agents would repeat 128 times; warnings and errors are what an operator needs from it. Its ``debug``
is every frame (``RUST_LOG=debug`` asks for it)."""

SERVICE_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"
"""Processes a launcher starts (their stderr is their log file in OUT/logs): when, how bad, from where."""
USER_FORMAT = "vantage: %(levelname)s: %(message)s"
"""A command a user runs: one plain line, as its errors are."""


class _Formatter(logging.Formatter):
    """Level names in lower case (``vantage: warning: ...``), as the CLI's own error lines are."""

    def format(self, record: logging.LogRecord) -> str:
        record = logging.makeLogRecord(record.__dict__)  # other handlers (a test's) see the record as it was
        record.levelname = record.levelname.lower()
        return super().format(record)


def level_name(given: str | None = None, default: str = DEFAULT_LEVEL) -> str:
    """The level in force: ``given`` (``--log-level``), else ``VANTAGE_LOG``, else ``default``; an
    unknown name in the environment is taken as the default (a bad --log-level is refused by argparse)."""
    name = (given or os.environ.get(LOG_ENV) or default).lower()
    return name if name in LEVELS else default


class _StderrHandler(logging.StreamHandler):
    """Writes to ``sys.stderr`` as it is when a record comes (a test's captured stream, a forked agent's
    log), not as it was when logging was set up."""

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, _):
        pass


def setup(level: str | None = None, service: bool = False) -> None:
    """Configure the root logger of this process: stderr, the level in force, the service or the user
    format. Called by the CLI before a command runs; again replaces only its own handler."""
    root = logging.getLogger()
    for handler in [h for h in root.handlers if isinstance(h, _StderrHandler)]:
        root.removeHandler(handler)
    handler = _StderrHandler()
    handler.setFormatter(_Formatter(SERVICE_FORMAT if service else USER_FORMAT))
    root.addHandler(handler)
    # a command a user runs says only what goes wrong unless asked; a service's log says what it does
    root.setLevel(level_name(level, DEFAULT_LEVEL if service else "warning").upper())

_routed_in: int | None = None
"""The process whose fd 1 was pointed at stderr."""


def route_zenoh_logs(level: str | None = None) -> None:
    """Zenoh's log on stderr, at the level matching ours. Zenoh writes to fd 1, which is the launcher's
    channel: fd 1 is pointed at stderr, and Python's stdout moves to a copy of the old fd 1, so the
    READY and FINAL lines still reach the launcher and Zenoh's lines land in the log."""
    global _routed_in
    import zenoh

    if _routed_in != os.getpid():  # once per process (a forked agent is a process of its own)
        sys.stdout.flush()
        channel = os.dup(1)
        os.dup2(2, 1)
        sys.stdout = os.fdopen(channel, "w", buffering=1, encoding="utf-8", errors="replace")
        _routed_in = os.getpid()
    os.environ.setdefault("NO_COLOR", "1")  # tracing's colours would be escape codes in a log file
    zenoh.init_log_from_env_or(ZENOH_LEVELS[level_name(level)])
