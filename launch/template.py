"""The agent template: one process of a run that imports what an agent imports, once, and forks the
run's agents from itself.

An exec'd agent spends ~0.35 s of CPU on its imports (numpy, zenoh, pydantic and its ~40 message and
scenario models) before it does anything: 64 agents, 22 CPU-seconds on a 2-core machine before round
0. A forked one starts with them done and shares their pages with its siblings until it writes them.
Each agent is still its own OS process, in its own session, with its own stdout pipe to the launcher
and its own command line (what ``ps`` and ``pkill -f`` see is what an exec'd agent's would be).

The template is single-threaded and opens no Zenoh session, so a fork copies no thread's state; it is
stopped after the agents. Requests and reports are datagrams on a Unix socket pair: the launcher sends
a command, its environment and the child's stdout (and stderr) descriptors; the template answers with
the child's pid, and reports each child's exit status as it is reaped. Multiprocessing's forkserver
does the fork but cannot give a child its own stdio, session and command line, nor report its status
to a process that did not start it through multiprocessing.
"""
from __future__ import annotations

import importlib
import logging
import os
import queue
import select
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Callable, Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from launch.process import LAUNCHER_PID, ChildProcess, die_with_launcher, vantage_command

log = logging.getLogger(__name__)

MAX_REQUEST = 1 << 20
SPAWN_S = 30.0
"""How long a fork may take to be answered: the template is idle but for forking."""


class SpawnRequest(BaseModel):
    """Launcher -> template: fork this ``vantage`` command line with this environment."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    request_id: int
    """Answered in the report of this request: a reply that comes after its spawn gave up is not taken
    for the next one's."""
    command: list[str]
    env: dict[str, str]


class Report(BaseModel):
    """Template -> launcher: a child forked (``spawned``), a request it could not read (``refused``,
    pid 0), or a child reaped (``exited``, with its status as Popen gives it: -N for signal N)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    event: Literal["spawned", "refused", "exited"]
    request_id: int | None = None
    """The request a ``spawned`` or ``refused`` report answers (None: unreadable, or ``exited``)."""
    pid: int = 0
    code: int | None = None


def main(socket_fd: int, preload: list[str], entry: Callable[[list[str]], int]) -> int:
    """The template process: import ``preload``, say READY, then fork an agent per request until the
    launcher closes its end (or SIGTERM). A child runs ``entry`` (the CLI's main) on its arguments."""
    from protocol.transport import exit_on_sigterm

    die_with_launcher()
    exit_on_sigterm()
    for module in preload:
        importlib.import_module(module)
    threads = len(os.listdir("/proc/self/task"))
    if threads > 1:  # a fork copies only the forking thread: a lock another one holds would never be released
        log.error("the agent template runs %d threads after importing %s; it forks only single-threaded",
                  threads, ", ".join(preload))
        return 1
    try:
        os.close(os.pidfd_open(os.getpid()))
    except OSError as error:  # Linux before 5.3
        log.error("the agent template needs pidfd_open: %s", error.strerror)
        return 1
    print(f"READY agent-template {' '.join(preload)} after {sum(os.times()[:2]):.3f} s of CPU", flush=True)
    return _serve(socket.socket(fileno=socket_fd), entry)


def _serve(channel: socket.socket, entry: Callable[[list[str]], int]) -> int:
    """Fork a child per request and report each one's exit status, until the launcher closes its end."""
    children: dict[int, int] = {}
    """pidfd -> pid of each child not yet reaped."""
    events = select.poll()  # not select(): a run may have more than FD_SETSIZE agents
    events.register(channel, select.POLLIN)
    while True:
        for source, _ in events.poll():
            if source != channel.fileno():
                events.unregister(source)
                os.close(source)
                pid = children.pop(source)
                _, status = os.waitpid(pid, 0)
                if not _tell(channel, Report(event="exited", pid=pid, code=os.waitstatus_to_exitcode(status))):
                    return 0
                continue
            data, fds, _, _ = socket.recv_fds(channel, MAX_REQUEST, 2)
            if not data:
                return 0  # the launcher is gone; its agents get SIGTERM as this process ends
            try:
                request = SpawnRequest.model_validate_json(data)
            except ValidationError:
                request = None
            pid = os.fork() if request is not None else -1
            asked = request.request_id if request is not None else None
            if pid == 0:
                _become(request, fds, [channel.fileno(), *children], entry)
            for fd in fds:
                os.close(fd)
            if pid > 0:
                pidfd = os.pidfd_open(pid)
                children[pidfd] = pid
                events.register(pidfd, select.POLLIN)
            answer = Report(event="spawned", request_id=asked, pid=pid) if pid > 0 else Report(event="refused",
                                                                                              request_id=asked)
            if not _tell(channel, answer):
                return 0


def _tell(channel: socket.socket, report: Report) -> bool:
    """Send ``report`` to the launcher; False if it is gone (its agents then end with this process)."""
    try:
        channel.send(report.model_dump_json().encode())
        return True
    except OSError:
        return False


def _become(request: SpawnRequest, fds: list[int], inherited: list[int], entry: Callable[[list[str]], int]):
    """In a forked child: become the ``vantage`` process the request describes (its ``command`` line
    and environment ``env``; stdout ``fds[0]``, stderr ``fds[1]`` if given); never returns."""
    code = 1
    try:
        for fd in inherited:
            os.close(fd)
        os.setsid()
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the template's: the command installs its own
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        for target, fd in zip((1, 2), fds):
            os.dup2(fd, target)
        for fd in (devnull, *fds):
            os.close(fd)
        command = request.command
        _retitle(command)  # first: it finds the memory it may overwrite through the environment as the process began
        sys.argv = command[1:]
        os.environ.clear()
        os.environ.update(request.env)
        os.environ[LAUNCHER_PID] = str(os.getppid())  # the process whose death ends this one
        code = entry(command[2:])
    except SystemExit as stop:
        code = 0 if stop.code is None else stop.code if isinstance(stop.code, int) else 1
    except BaseException:
        traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)


def _retitle(command: list[str]) -> None:
    """Show ``command`` as this process's command line (a warning, not a failure, where it cannot)."""
    try:
        from setproctitle import setproctitle

        setproctitle(shlex.join(command))
    except (ImportError, OSError) as error:
        log.warning("cannot set the process title: %s", error)


class AgentTemplate:
    """The launcher's end of a template process: :meth:`spawn` forks a ``vantage`` command from it."""

    SUPPORTED = sys.platform == "linux" and hasattr(os, "pidfd_open")
    """Where a run forks its agents (pidfd, SCM_RIGHTS, PR_SET_PDEATHSIG); elsewhere it execs them."""

    def __init__(self, preload: list[str], log: Path | None = None):
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.process = ChildProcess(vantage_command("agent-template", "--socket-fd", str(theirs.fileno()), *preload),
                                    "agent-template", log=log, pass_fds=(theirs.fileno(),))
        theirs.close()
        self._channel = ours
        self._spawned: queue.Queue[Report | None] = queue.Queue()
        self._spawning = threading.Lock()
        self._next_request = 0
        self._table = threading.Lock()
        self._children: dict[int, ForkedChild] = {}
        self._early: dict[int, int] = {}
        """pid -> exit code reported before spawn() had registered the child."""
        threading.Thread(target=self._read, daemon=True).start()

    def spawn(self, command: list[str], env: dict[str, str], stderr=None) -> ForkedChild:
        """Fork ``command`` (a :func:`vantage_command`) with environment ``env``; ``stderr`` None keeps the
        launcher's, else a file or ``subprocess.DEVNULL``. Raises RuntimeError if the template is gone."""
        if command[:2] != vantage_command()[:2]:
            raise ValueError(f"the agent template runs vantage commands only, not {command[:2]}")
        read_end, write_end = os.pipe()
        devnull = os.open(os.devnull, os.O_WRONLY) if stderr == subprocess.DEVNULL else None
        fds = [write_end]
        if devnull is not None:
            fds.append(devnull)
        elif stderr is not None:
            fds.append(stderr.fileno())
        with self._spawning:
            self._next_request += 1
            try:
                request = SpawnRequest(request_id=self._next_request, command=command, env=env)
                socket.send_fds(self._channel, [request.model_dump_json().encode()], fds)
                pid = self._answer(request.request_id, time.monotonic() + SPAWN_S)
            except OSError:
                pid = None
            finally:  # the child has its copies
                os.close(write_end)
                if devnull is not None:
                    os.close(devnull)
        if pid is None:
            os.close(read_end)
            raise RuntimeError(f"the agent template (pid {self.process.pid}) did not fork {command[2]}")
        child = ForkedChild(pid, open(read_end, encoding="utf-8", errors="replace"), command)
        with self._table:
            self._children[pid] = child
            if pid in self._early:
                child.exited(self._early.pop(pid))
        return child

    def _answer(self, request_id: int, deadline: float) -> int | None:
        """The pid forked for ``request_id`` (None: refused, the template gone, or no answer by ``deadline``).
        A fork answered after its request gave up has nobody to read it: it is stopped."""
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                report = self._spawned.get(timeout=remaining)
            except queue.Empty:
                break
            if report is None:
                self._spawned.put(None)  # gone for every later request too
                return None
            if report.request_id == request_id:
                return report.pid or None
            if report.pid:
                log.warning("the agent template forked pid %d after its request gave up; stopping it", report.pid)
                _kill_group(report.pid)
        return None

    def _read(self) -> None:
        """Replies and exit reports, until the template is gone; then wait for what it left running."""
        while True:
            try:
                data = self._channel.recv(MAX_REQUEST)
            except OSError:
                data = b""
            if not data:
                break
            report = Report.model_validate_json(data)
            if report.event != "exited":
                self._spawned.put(report)
                continue
            with self._table:
                child = self._children.get(report.pid)
                if child is None:
                    self._early[report.pid] = report.code
                else:
                    child.exited(report.code)
        self._channel.close()  # a run in a long-lived process (vantage sweep) must not keep it
        self._spawned.put(None)
        with self._table:
            left = [child for child in self._children.values() if child.returncode is None]
        _await_orphans(left)


def _kill_group(pid: int) -> None:
    """SIGKILL ``pid`` and its group (it may not have made its own session yet)."""
    for kill in (os.kill, os.killpg):
        try:
            kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass


def _await_orphans(children: list[ForkedChild]) -> None:
    """Children of a template that died before reporting them: its death sent them SIGTERM
    (PR_SET_PDEATHSIG), their exit status went to whoever reaped them. Each is marked exited with
    -SIGTERM once it has gone."""
    waiting: dict[int, ForkedChild] = {}
    events = select.poll()
    for child in children:
        try:
            pidfd = os.pidfd_open(child.pid)
        except ProcessLookupError:
            child.exited(-signal.SIGTERM)
            continue
        waiting[pidfd] = child
        events.register(pidfd, select.POLLIN)
    while waiting:
        for pidfd, _ in events.poll():
            events.unregister(pidfd)
            os.close(pidfd)
            waiting.pop(pidfd).exited(-signal.SIGTERM)


class ForkedChild:
    """What the launcher uses of :class:`subprocess.Popen` (pid, stdout, poll, wait, returncode), for a
    child of the agent template."""

    def __init__(self, pid: int, stdout, command: list[str]):
        self.pid, self.stdout, self.args = pid, stdout, command
        self.returncode: int | None = None
        self._gone = threading.Event()

    def exited(self, code: int) -> None:
        self.returncode = code
        self._gone.set()

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self._gone.wait(timeout):
            raise subprocess.TimeoutExpired(self.args, timeout)
        return self.returncode
