"""A cuttable link between one agent and the router, for the ``partition`` fault.

The agent connects to the relay (a TCP port of the launcher's) instead of the router. While the link
is up, bytes pass both ways untouched. While it is cut, nothing passes, either way: what either side
sends waits in the relay and in the kernel's buffers, a close is not passed on, and a new connection
is accepted but not joined to the router. That is what a pulled cable does to TCP, without the root
rights a network namespace needs: each side's Zenoh lease runs out on its own and the agent, cut off,
tries to reconnect; when the link comes back the held bytes arrive (or the connection that Zenoh gave
up is closed) and the reconnection goes through.
"""
from __future__ import annotations

import socket
import threading

CHUNK = 65536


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
        threading.Thread(target=self._accept, name="relay-accept", daemon=True).start()

    def cut(self) -> None:
        self._up.clear()

    def restore(self) -> None:
        self._up.set()

    def close(self) -> None:
        self._closed = True
        self._up.set()  # pumps waiting to pass a chunk see the end
        with self._lock:
            sockets, self._sockets = self._sockets + [self._listener], []
        for sock in sockets:
            _close(sock)

    def _keep(self, sock: socket.socket) -> bool:
        with self._lock:
            if self._closed:
                return False
            self._sockets.append(sock)
            return True

    def _accept(self) -> None:
        while not self._closed:
            try:
                agent, _ = self._listener.accept()
            except OSError:
                return
            if self._keep(agent):
                threading.Thread(target=self._join, args=(agent,), name="relay-join", daemon=True).start()
            else:
                _close(agent)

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
