"""The partition fault's relay (launch/relay.py): bytes pass while the link is up, wait while it is cut,
and an agent can ask for the cut itself through the relay's control port (protocol.faults.cut_own_link)."""
import socket
import threading

from launch.relay import Relay
from protocol.faults import RELAY_CONTROL_ENV, cut_own_link


def _echo_server() -> tuple[socket.socket, str]:
    server = socket.create_server(("127.0.0.1", 0))

    def serve():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            threading.Thread(target=lambda c=conn: [c.sendall(chunk) for chunk in iter(lambda: c.recv(1024), b"")],
                             daemon=True).start()

    threading.Thread(target=serve, daemon=True).start()
    return server, f"tcp/127.0.0.1:{server.getsockname()[1]}"


def test_an_agent_cuts_its_own_link_for_the_seconds_asked(monkeypatch):
    server, upstream = _echo_server()
    relay = Relay(upstream)
    host, port = relay.endpoint.split("/", 1)[1].rsplit(":", 1)
    try:
        with socket.create_connection((host, int(port)), timeout=5) as link:
            link.sendall(b"a")
            assert link.recv(1) == b"a"
            monkeypatch.setenv(RELAY_CONTROL_ENV, relay.control)
            assert cut_own_link(1.0)
            link.sendall(b"b")
            link.settimeout(0.3)
            try:
                held = link.recv(1)
            except TimeoutError:
                held = b""
            assert held == b""  # cut: nothing passes
            link.settimeout(5)
            assert link.recv(1) == b"b"  # back after the second asked: what waited arrives
    finally:
        relay.close()
        server.close()


def test_without_a_relay_the_cut_is_refused_not_raised(monkeypatch):
    monkeypatch.delenv(RELAY_CONTROL_ENV, raising=False)
    assert cut_own_link(1.0) is False
