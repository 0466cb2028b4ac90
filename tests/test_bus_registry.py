"""Real processes over a real Zenoh router on 127.0.0.1: messages, registry, presence, PING/ACK."""
from __future__ import annotations

import json
import signal
import subprocess
import time

import pytest
import zenoh

from launch.process import ChildProcess, vantage_command
from conftest import ROOT
from protocol import keys
from protocol.codec import Decoder, encode
from protocol.messages import PING, Envelope
from protocol.transport import client_config

IDLE = str(ROOT / "tests" / "peers" / "idle_agent.py")


def idle_agent(endpoint, agent_id, session="s1", liveness=2.0, lease=None):
    import sys

    command = [sys.executable, IDLE, "--id", agent_id, "--session", session, "--connect", endpoint,
               "--liveness", str(liveness)]
    if lease is not None:
        command += ["--lease", str(lease)]
    process = ChildProcess(command, agent_id)
    process.wait_ready(30)
    return process


@pytest.fixture
def agents(router):
    started = []

    def start(*args, **kwargs):
        started.append(idle_agent(router, *args, **kwargs))
        return started[-1]

    yield start
    for process in started:
        process.stop()


def test_ping_is_answered_through_the_router(router, agents):
    agents("cam-1")
    seen = []
    with zenoh.open(client_config(router)) as session:
        decoder = Decoder("s1")
        session.declare_subscriber(keys.all_messages("s1"), lambda s: seen.append(decoder.decode(s.payload.to_bytes())))
        ping = Envelope(msg_id=0, sender="tester", receiver="cam-1", session="s1", round=0, content=PING())
        deadline = time.monotonic() + 10
        while not any(m is not None and m.type == "ACK" for m in seen) and time.monotonic() < deadline:
            session.put(keys.message("s1", "cam-1", "tester"), encode(ping.model_copy(update={"msg_id": len(seen) + 1})))
            time.sleep(0.2)
    acks = [m for m in seen if m is not None and m.type == "ACK"]
    assert acks and acks[0].sender == "cam-1" and acks[0].receiver == "tester"


def test_registry_lists_live_agents(router, agents):
    one, two = agents("cam-1"), agents("cam-2")
    done = subprocess.run(vantage_command("registry", "--connect", router, "--json"), capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    records = {r["id"]: r for r in json.loads(done.stdout)}
    assert set(records) == {"cam-1", "cam-2"}
    assert records["cam-1"]["pid"] == one.pid and records["cam-2"]["pid"] == two.pid
    assert records["cam-1"]["sensor"] == {"kind": "idle"} and records["cam-1"]["session"] == "s1"


def wait_line(process, prefix, timeout_s):
    return process.wait_for(prefix, timeout_s)


def test_kill_minus_nine_is_noticed_by_the_closed_socket_not_the_lease(router, agents):
    """A killed process's socket closes and its token goes at once (within a second when the machine is
    idle); a lease of 6 s would only end later. Half the lease tells the two apart on a loaded machine."""
    watcher = agents("cam-1", lease=6.0)
    victim = agents("cam-2", lease=6.0)
    wait_line(watcher, "JOINED cam-2", 10)
    killed_at = time.time()
    victim.signal(signal.SIGKILL)
    line = wait_line(watcher, "LOST cam-2", 10)
    delay = float(line.split()[2]) - killed_at
    print(f"kill -9 noticed after {delay * 1000:.0f} ms")
    assert "liveliness" in line and delay < 6.0 / 2


def test_a_stopped_agent_is_suspected_and_pinged_but_dropped_only_when_its_token_goes(router, agents):
    """Slow is not dead: a SIGSTOPped agent keeps its token until the lease (3 s here) runs out. Before
    that it is only PINGed (it cannot answer); it is dropped when the token vanishes, not on PINGs."""
    watcher = agents("cam-1", liveness=0.5, lease=3)
    victim = agents("cam-2", liveness=0.5, lease=3)
    wait_line(watcher, "JOINED cam-2", 10)
    stopped_at = time.time()
    victim.signal(signal.SIGSTOP)
    try:
        line = wait_line(watcher, "LOST cam-2", 15)
    finally:
        victim.signal(signal.SIGCONT)
    delay = float(line.split()[2]) - stopped_at
    assert "liveliness token vanished" in line
    assert delay >= 3.0, delay  # not before the lease: the PINGs it could not answer did not drop it


def test_sessions_do_not_see_each_other(router, agents):
    first = agents("cam-1", session="s1")
    agents("cam-2", session="s2")
    agents("cam-3", session="s1")
    # cam-2 was live before cam-3 started: a leaked event for it would have come first
    wait_line(first, "JOINED cam-3", 10)
    lines = []
    while not first.lines.empty():
        lines.append(first.lines.get())
    assert not any("cam-2" in (line or "") for line in lines)


def test_routers_started_together_each_listen_where_their_ready_line_says():
    """Port 0: the OS gives each router its own port, and READY names it (a port probed free and bound
    later could be taken by a router started beside it)."""
    from launch.process import stop_all
    from protocol.transport import any_port, open_session

    buses = [ChildProcess(vantage_command("bus", "--listen", any_port()), f"bus-{k}") for k in range(3)]
    try:
        endpoints = [bus.wait_ready(30).split()[2] for bus in buses]
        assert len(set(endpoints)) == 3 and all(not e.endswith(":0") for e in endpoints)
        for endpoint in endpoints:
            with open_session(client_config(endpoint), endpoint) as session:
                assert session.info.routers_zid()
    finally:
        stop_all(buses)
