"""A cuttable link between one agent and the router, for the ``partition`` fault.

The agent connects to the relay (a TCP port of the launcher's) instead of the router. While the link
is up, bytes pass both ways untouched. While it is cut, nothing passes, either way: what either side
sends waits in the relay and in the kernel's buffers, a close is not passed on, and a new connection
is accepted but not joined to the router. That is what a pulled cable does to TCP, without the root
rights a network namespace needs: each side's Zenoh lease runs out on its own and the agent, cut off,
tries to reconnect; when the link comes back the held bytes arrive (or the connection that Zenoh gave
up is closed) and the reconnection goes through.

A partition at a round is asked for by the agent itself, as it begins that round (as a kill at a round
is): through the relay's control port, whose address the launcher gives it in ``VANTAGE_RELAY_CONTROL``.
The launcher, watching the bus, came too late when rounds were quick: under load a 3-camera run had
ended before it saw round 1.
"""
from __future__ import annotations

import logging
import socket
import threading

CHUNK = 65536

log = logging.getLogger(__name__)


class Relay:
    """Forwards every connection made to :attr:`endpoint` to ``upstream`` (``tcp/HOST:PORT``, or ``tls/``:
    the bytes pass through unread, and the endpoint keeps the upstream's scheme)."""

    def __init__(self, upstream: str):
        scheme, address = upstream.split("/", 1)
        host, port = address.rsplit(":", 1)
        self.upstream = (host, int(port))
        self._listener = socket.create_server(("127.0.0.1", 0))  # its own socket: the port is the one bound
        self.endpoint = f"{scheme}/127.0.0.1:{self._listener.getsockname()[1]}"
        self._up = threading.Event()
        self._up.set()
        self._closed = False
        self._sockets: list[socket.socket] = []
        self._lock = threading.Lock()
        self._control = socket.create_server(("127.0.0.1", 0))
        self.control = f"127.0.0.1:{self._control.getsockname()[1]}"
        """Where the agent asks for its link to be cut (protocol.faults.cut_own_link), ``HOST:PORT``."""
        for listener, handle, name in ((self._listener, self._connected, "relay-accept"),
                                       (self._control, self._control_request, "relay-control")):
            threading.Thread(target=self._accept, args=(listener, handle), name=name, daemon=True).start()

    def cut_for(self, seconds: float) -> None:
        """Cut the link now and restore it ``seconds`` later (unless :meth:`close` comes first)."""
        log.info("fault: link cut for %g s", seconds)
        self._up.clear()
        timer = threading.Timer(seconds, self._restore_after_cut)
        timer.daemon = True
        timer.start()

    def _restore_after_cut(self) -> None:
        if not self._closed:
            log.info("fault: link back")
            self.restore()

    def restore(self) -> None:
        self._up.set()

    def close(self) -> None:
        self._closed = True
        self._up.set()  # pumps waiting to pass a chunk see the end
        with self._lock:
            sockets, self._sockets = self._sockets + [self._listener, self._control], []
        for sock in sockets:
            _close(sock)

    def _keep(self, sock: socket.socket) -> bool:
        with self._lock:
            if self._closed:
                return False
            self._sockets.append(sock)
            return True

    def _accept(self, listener: socket.socket, handle) -> None:
        while not self._closed:
            try:
                connection, _ = listener.accept()
            except OSError:
                return
            handle(connection)

    def _connected(self, agent: socket.socket) -> None:
        if self._keep(agent):
            threading.Thread(target=self._join, args=(agent,), name="relay-join", daemon=True).start()
        else:
            _close(agent)

    def _control_request(self, client: socket.socket) -> None:
        """One request a connection: ``cut SECONDS``, answered ``cut`` once the link is cut."""
        with client:
            try:
                seconds = float(client.makefile().readline().removeprefix("cut "))
            except (OSError, ValueError):
                return
            self.cut_for(seconds)
            try:
                client.sendall(b"cut\n")
            except OSError:
                pass

    def _join(self, agent: socket.socket) -> None:
        self._up.wait()  # a connection made during a cut reaches the router only when the link is back
        try:
            router = socket.create_connection(self.upstream, timeout=5)
            router.settimeout(None)
        except OSError:
            _close(agent)
            return
        if not self._keep(router):
            _close(agent)
            _close(router)
            return
        for source, sink in ((agent, router), (router, agent)):
            threading.Thread(target=self._pump, args=(source, sink), name="relay-pump", daemon=True).start()

    def _pump(self, source: socket.socket, sink: socket.socket) -> None:
        try:
            while chunk := source.recv(CHUNK):
                self._up.wait()
                sink.sendall(chunk)
        except OSError:
            pass
        self._up.wait()  # not even a close passes a cut link
        _close(source)
        _close(sink)


def _close(sock: socket.socket) -> None:
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()
