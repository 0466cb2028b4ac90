"""The agent template (launch/template.py): what it forks is a process of its own (session, command
line, exit status), a run's agents are forked from it, nothing it forked outlives it, and it forks
only single-threaded (else the run execs its agents)."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import psutil
import pytest

from conftest import ROOT, agent_processes, logs_ready, slow_scenario
from launch.process import ChildProcess, stop_all, vantage_command
from launch.session import RunOptions, Session
from launch.template import AgentTemplate, SpawnRequest
from protocol.transport import any_port
from scene.scenario import load_scenario


HEAVY_LIBRARIES = ("numba", "llvmlite", "embreex", "scipy", "python_fcl", "fcl", "PIL", "trimesh")
"""What an agent must not load: its native parts show in its memory maps (trimesh by its modules, below)."""


def test_an_agent_imports_none_of_the_geometry_libraries():
    code = "import sys, launcher, agents.camera_agent; print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))"
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert not set(HEAVY_LIBRARIES) & set(done.stdout.split())


@pytest.fixture
def template():
    template = AgentTemplate(["agents.camera_agent"])
    try:
        template.process.wait_ready(120)
        yield template
    finally:
        stop_all([template.process])


def _bus(template: AgentTemplate) -> tuple[ChildProcess, list[str]]:
    command = vantage_command("bus", "--listen", any_port())
    bus = ChildProcess(command, "bus", template=template)
    bus.wait_ready(60)
    return bus, command


def test_a_forked_process_has_its_own_session_command_line_and_exit_status(template):
    bus, command = _bus(template)
    try:
        process = psutil.Process(bus.pid)
        assert process.ppid() == template.process.pid
        assert os.getpgid(bus.pid) == bus.pid and os.getsid(bus.pid) == bus.pid  # stopped by group, as exec'd ones
        assert " ".join(process.cmdline()).split() == command  # what ps and pkill -f see
        bus.signal(signal.SIGKILL)
        assert bus.popen.wait(10) == -signal.SIGKILL
    finally:
        stop_all([bus])
    wrong = ChildProcess(vantage_command("registry", "--no-such-option"), "wrong", template=template,
                         stderr=subprocess.DEVNULL)
    assert wrong.popen.wait(60) == 2  # argparse's status, reported by the template


def test_nothing_forked_outlives_the_template(template):
    bus, _ = _bus(template)
    try:
        os.kill(template.process.pid, signal.SIGKILL)
        assert bus.popen.wait(10) == -signal.SIGTERM  # what its death sends them
        assert not psutil.pid_exists(bus.pid) or psutil.Process(bus.pid).status() == psutil.STATUS_ZOMBIE
    finally:
        stop_all([bus])


def test_a_run_forks_its_agents_from_the_template(tmp_path):
    out = tmp_path / "out"
    launcher = subprocess.Popen([sys.executable, str(ROOT / "launcher.py"), "run", str(slow_scenario(tmp_path)),
                                 "--out", str(out)],
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        agents: dict[str, psutil.Process] = {}
        deadline = time.monotonic() + 120
        while len(agents) < 3 and launcher.poll() is None and time.monotonic() < deadline:
            agents = agent_processes(launcher.pid)
            time.sleep(0.05)
        parents = {name: " ".join(agent.parent().cmdline()).split()[2] for name, agent in agents.items()}
        assert parents == {"cam-1": "agent-template", "cam-2": "agent-template", "cam-3": "agent-template"}
        assert logs_ready(out / "logs", agents, time.monotonic() + 120)
        for name, agent in agents.items():  # lean (issue 14 item 5): the geometry is the scene server's
            heavy = {lib for lib in HEAVY_LIBRARIES for mapped in agent.memory_maps() if f"/{lib}" in mapped.path}
            assert not heavy, f"{name} has loaded {heavy}"
        _, stderr = launcher.communicate(timeout=300)
        assert launcher.returncode == 0, stderr
        assert "by exec" not in stderr
    finally:
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGKILL)
            launcher.wait(10)


def test_a_template_that_runs_threads_refuses_and_the_run_execs_its_agents(tmp_path, monkeypatch, caplog):
    (tmp_path / "starts_a_thread.py").write_text("import threading, time\n"
                                                 "threading.Thread(target=time.sleep, args=(60,), daemon=True).start()\n")
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))
    scenario = ROOT / "scenarios" / "multi_target_2cams.yaml"
    session = Session(str(scenario), load_scenario(scenario), RunOptions(out=str(tmp_path / "out")))
    session.template = AgentTemplate(["starts_a_thread"], log=tmp_path / "template.log")
    session.processes.append(session.template.process)
    try:
        session._template_ready()
        assert session.template is None
        assert [r.levelname for r in caplog.records if "starting the agents by exec" in r.getMessage()] == ["WARNING"]
        assert "forks only single-threaded" in (tmp_path / "template.log").read_text()
        assert session.processes[0].popen.wait(10) == 1
    finally:
        stop_all(session.processes)


def test_a_request_it_cannot_read_is_refused_and_it_serves_on(template):
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        socket.send_fds(template._channel, [b'{"command": 3}'], [devnull])
    finally:
        os.close(devnull)
    report = template._spawned.get(timeout=10)
    assert report.event == "refused" and report.pid == 0  # no fork
    bus, _ = _bus(template)
    stop_all([bus])


def test_a_late_reply_is_not_taken_for_the_next_spawn(template):
    """A request whose spawn gave up (its reply came after SPAWN_S) is answered before the next one: the
    next spawn takes its own child, and the late one, which nobody reads, is stopped."""
    read_end, write_end = os.pipe()
    late = vantage_command("bus", "--listen", any_port(), "--lease-s", "7")  # told apart from _bus's by its lease
    request = SpawnRequest(request_id=10_000, command=late, env=dict(os.environ))
    try:
        socket.send_fds(template._channel, [request.model_dump_json().encode()], [write_end])
        bus, command = _bus(template)
    finally:
        os.close(write_end)
        os.close(read_end)
    try:
        assert " ".join(psutil.Process(bus.pid).cmdline()).split() == command
        orphans = [c for c in psutil.Process(template.process.pid).children() if c.pid != bus.pid]
        psutil.wait_procs(orphans, timeout=10)
        assert all(not c.is_running() or c.status() == psutil.STATUS_ZOMBIE for c in orphans)
    finally:
        stop_all([bus])
