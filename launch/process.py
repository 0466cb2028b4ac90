"""Child processes of Vantage (bus, scene server, agents): started in their own process group,
ready when they print a ``READY`` line, stopped by group with a bounded wait."""
from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from protocol.faults import LAUNCHER_PID

ROOT = Path(__file__).resolve().parent.parent
ONE_THREAD = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
"""A run is many processes on few cores: a BLAS thread pool in each of them would fight the others (16
agents' 64 x 64 products took 20x longer with pools than without)."""
PR_SET_PDEATHSIG = 1


def die_with_launcher() -> None:
    """In a child of a run: end (SIGTERM, which every Vantage process turns into a clean exit) when the
    process that started it ends, SIGKILL included, so that no bus, scene server or agent outlives its
    launcher. Linux's PR_SET_PDEATHSIG; elsewhere nothing is done."""
    parent = os.environ.get(LAUNCHER_PID)
    if not parent:
        return  # started by hand: it lives as long as its user wants
    try:
        import ctypes

        if ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM) != 0:
            return
    except (OSError, AttributeError):
        return
    if os.getppid() != int(parent):  # a wrapper (ip netns exec) between us, or the launcher already gone
        try:
            os.kill(int(parent), 0)
        except ProcessLookupError:
            os._exit(4)  # it died before the request took effect
        except (PermissionError, ValueError):
            pass


def ensure_bytecode() -> None:
    """Compile Vantage's modules to bytecode where it is missing or stale. With PYTHONDONTWRITEBYTECODE
    set (as on CI machines) no process writes it, and every agent compiled every module from source:
    ~50 ms of CPU each, 64 times. Reading bytecode is never disabled; an unwritable tree is left as it is."""
    if not sys.dont_write_bytecode:
        return
    import compileall

    for package in sorted(init.parent for init in ROOT.glob("*/__init__.py")):
        compileall.compile_dir(package, quiet=2)
    compileall.compile_file(ROOT / "launcher.py", quiet=2)


def vantage_command(*args: str) -> list[str]:
    """The command line of a ``vantage`` subcommand, run with this interpreter."""
    return [sys.executable, str(ROOT / "launcher.py"), *args]


class ChildProcess:
    """A process in its own session; its stdout lines are queued as they arrive. With ``log``, that file
    gets both its stdout lines and (unless ``stderr`` says otherwise) its stderr, where its log goes.
    Exec'd, or forked from ``template`` (a :class:`launch.template.AgentTemplate`)."""

    def __init__(self, command: list[str], name: str, stderr=None, env: dict | None = None, log: Path | None = None,
                 template=None, pass_fds: tuple[int, ...] = ()):
        self.name, self.log = name, log
        self._sink = _open_log(log)
        if stderr is None:
            stderr = self._sink
        env = {**os.environ, **ONE_THREAD, LAUNCHER_PID: str(os.getpid()), **(env or {})}
        try:
            if template is not None:
                self.popen = template.spawn(command, env, stderr)
            else:
                self.popen = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=stderr, stdin=subprocess.DEVNULL,
                                              text=True, start_new_session=True, env=env, pass_fds=pass_fds)
        except BaseException:
            if self._sink is not None:
                self._sink.close()
            raise
        self.lines: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return self.popen.pid

    def _read(self) -> None:
        for line in self.popen.stdout:
            self.lines.put(line.rstrip("\n"))
            if self._sink is not None:
                self._sink.write(line)
        if self._sink is not None:
            self._sink.close()
        self.lines.put(None)

    def last_log_line(self) -> str:
        """The last line of this process's log ("" if none), to say why it failed."""
        try:
            lines = self.log.read_text(errors="replace").strip().splitlines() if self.log else []
        except OSError:
            return ""
        return lines[-1] if lines else ""

    def wait_for(self, prefix: str, timeout_s: float) -> str:
        """The first stdout line starting with ``prefix``; raises TimeoutError or RuntimeError."""
        return self.wait_until(lambda line: line.startswith(prefix), repr(prefix), timeout_s)

    def wait_until(self, wanted, what: str, timeout_s: float) -> str:
        """The first stdout line for which ``wanted(line)`` holds (``what``: its description, for the errors)."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"{self.name} printed no {what} line within {timeout_s:.0f} s")
            try:
                line = self.lines.get(timeout=remaining)
            except queue.Empty:
                continue
            if line is None:
                code, last = self.popen.wait(), self.last_log_line()
                said = f"; its log ({self.log}) ends: {last}" if last else ""
                raise RuntimeError(f"{self.name} exited (code {code}) before printing {what}{said}")
            if wanted(line):
                return line

    def wait_ready(self, timeout_s: float = 60.0) -> str:
        return self.wait_for("READY", timeout_s)

    def signal(self, signum: int) -> None:
        try:
            os.killpg(self.popen.pid, signum)
        except ProcessLookupError:
            pass

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM the process group, then SIGKILL what is left after ``timeout_s``."""
        return stop_all([self], timeout_s)[0]


def _open_log(path: Path | None):
    """``path`` emptied and opened for appending, line by line (the child's stderr writes to it too, at
    its end, so neither overwrites the other); None if there is no path or it cannot be written: a log
    must not stop the run."""
    if path is None:
        return None
    try:
        path.write_text("")
        return open(path, "a", encoding="utf-8", buffering=1)
    except OSError:
        return None


def start_bus(*args: str, name: str = "bus", scheme: str = "tcp", host: str = "127.0.0.1", timeout_s: float = 30.0,
              **options) -> tuple[ChildProcess, str]:
    """``vantage bus`` on a port the OS gives (``args``: its other options, ``options``: ChildProcess's);
    (the process, the endpoint its READY line names). Stopped again if it never gets ready."""
    from protocol.transport import any_port

    bus = ChildProcess(vantage_command("bus", "--listen", any_port(host, scheme), *args), name, **options)
    try:
        return bus, bus.wait_ready(timeout_s).split()[2]
    except BaseException:
        bus.stop()
        raise


def stop_all(processes: list[ChildProcess], timeout_s: float = 5.0) -> list[int | None]:
    """SIGTERM every process group at once, then SIGKILL what is left after ``timeout_s`` in all: a run
    of 64 agents stops in one timeout, not 64."""
    for process in processes:
        if process.popen.poll() is None:
            process.signal(signal.SIGCONT)  # a stopped process cannot act on SIGTERM
            process.signal(signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    for process in processes:
        try:
            process.popen.wait(max(deadline - time.monotonic(), 0.0))
        except subprocess.TimeoutExpired:
            pass
        process.signal(signal.SIGKILL)  # what is left, and anything the leader left in its group
        process.popen.wait(timeout_s)
    return [process.popen.returncode for process in processes]
