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

ROOT = Path(__file__).resolve().parent.parent
ONE_THREAD = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
"""A run is many processes on few cores: a BLAS thread pool in each of them would fight the others (16
agents' 64 x 64 products took 20x longer with pools than without)."""
LAUNCHER_PID = "VANTAGE_LAUNCHER_PID"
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
    """A process in its own session; its stdout lines are queued as they arrive (and kept in ``log``).
    Exec'd, or forked from ``template`` (a :class:`launch.template.AgentTemplate`)."""

    def __init__(self, command: list[str], name: str, stderr=None, env: dict | None = None, log: Path | None = None,
                 template=None, pass_fds: tuple[int, ...] = ()):
        self.name, self.log = name, log
        env = {**os.environ, **ONE_THREAD, LAUNCHER_PID: str(os.getpid()), **(env or {})}
        if template is not None:
            self.popen = template.spawn(command, env, stderr)
        else:
            self.popen = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=stderr, stdin=subprocess.DEVNULL,
                                          text=True, start_new_session=True, env=env, pass_fds=pass_fds)
        self.lines: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return self.popen.pid

    def _read(self) -> None:
        try:
            sink = open(self.log, "w", encoding="utf-8", buffering=1) if self.log is not None else None
        except OSError:
            sink = None  # a log that cannot be written must not stop the run
        for line in self.popen.stdout:
            self.lines.put(line.rstrip("\n"))
            if sink is not None:
                sink.write(line)
        if sink is not None:
            sink.close()
        self.lines.put(None)

    def wait_for(self, prefix: str, timeout_s: float) -> str:
        """The first stdout line starting with ``prefix``; raises TimeoutError or RuntimeError."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"{self.name} printed no {prefix!r} line within {timeout_s:.0f} s")
            try:
                line = self.lines.get(timeout=remaining)
            except queue.Empty:
                continue
            if line is None:
                raise RuntimeError(f"{self.name} exited (code {self.popen.wait()}) before printing {prefix!r}")
            if line.startswith(prefix):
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
