"""No orphans: when the launcher of a run dies, SIGKILL included, its bus, scene server and agents end
within the liveness timeout (issue 14 item 6)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from conftest import ROOT, logs_ready, slow_scenario

LIVENESS_S = 2.0


@pytest.mark.parametrize("extra", [[], ["--rerun", "serve"]], ids=["plain", "served"])
def test_a_sigkilled_launcher_leaves_no_process_behind(tmp_path, extra):
    """Served: the rerun viewer binary too (not a Vantage process: launch/tied.py ties it)."""
    out = tmp_path / "out"
    launcher = subprocess.Popen([sys.executable, str(ROOT / "launcher.py"), "run", str(slow_scenario(tmp_path, liveness_timeout_s=LIVENESS_S)),
                                 "--out", str(out), *extra], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
    children: list[psutil.Process] = []
    try:
        assert logs_ready(out / "logs", ["scene-server", "cam-1", "cam-2", "cam-3"], time.monotonic() + 120)
        children = psutil.Process(launcher.pid).children(recursive=True)
        assert len(children) >= 5 and launcher.poll() is None  # bus, scene server, 3 agents, mid-run
        if extra:
            assert any("--serve-web" in " ".join(child.cmdline()) for child in children)
        os.kill(launcher.pid, signal.SIGKILL)
        launcher.wait(10)
        gone, alive = psutil.wait_procs(children, timeout=3 * LIVENESS_S)
        assert not alive, f"left behind: {[(p.pid, p.cmdline()) for p in alive]}"
        assert not (out / "result.json").exists()  # nothing half-written either
    finally:
        for child in children:
            try:
                child.kill()
            except psutil.NoSuchProcess:
                pass
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGKILL)
            launcher.wait(10)


WAITER = """
import signal, threading
from protocol.transport import exit_on_sigterm, wait_for_signal
exit_on_sigterm(7)
def other():
    wchan = f"/proc/self/task/{threading.main_thread().native_id}/wchan"
    while open(wchan).read() in ("0", "") or "futex" in open(wchan).read():  # until main blocks, not on the GIL
        pass
    print("READY", flush=True)
    signal.pthread_kill(threading.get_ident(), signal.SIGTERM)  # taken by this thread, not the main one
threading.Thread(target=other).start()
wait_for_signal()
"""


def test_a_server_waiting_for_its_end_wakes_when_another_thread_takes_the_sigterm():
    """The kernel may hand a process's SIGTERM to any thread; a main thread in ``time.sleep`` then slept on
    and a scene server outlived its killed launcher. Here the signal is aimed at a second thread."""
    waiter = subprocess.Popen([sys.executable, "-c", WAITER], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                              start_new_session=True)
    try:
        assert waiter.stdout.readline().strip() == "READY"
        assert waiter.wait(10) == 7
    finally:
        if waiter.poll() is None:
            os.killpg(waiter.pid, signal.SIGKILL)
            waiter.wait(10)
