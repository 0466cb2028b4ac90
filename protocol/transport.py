"""Zenoh sessions for Vantage: explicit endpoints, no multicast scouting, lease from the scenario.

Every process of a run is a Zenoh client of one router (``vantage bus``); the
router is the only process that listens. Zenoh config values are JSON5 text.
"""
from __future__ import annotations

import json
import os
import select
import signal
import sys
from pathlib import Path

import zenoh

DEFAULT_LEASE_S = 2.0
LEASE_FACTOR = 3.0
"""Zenoh lease = 3 liveness timeouts. A process that dies closes its socket and its token goes at once,
whatever the lease; the lease only decides when a process that is alive but starved of CPU (32 agents
on 2 cores) is cut off. With lease = liveness timeout, starved agents lost their sessions, their tokens
vanished and came back, and the others had dropped them for good; a hung process is still found by
three unanswered PINGs."""


ROUTER_GONE = signal.SIGUSR1
"""What a launcher sends its agents when its router is gone (it watches it): they end at once, instead of
waiting a lease for a link that may only be down a while."""


def lease_for(liveness_timeout_s: float) -> float:
    return LEASE_FACTOR * liveness_timeout_s


def any_port(host: str = "127.0.0.1", scheme: str = "tcp") -> str:
    """An endpoint (``tcp`` or ``tls``, both over TCP) to listen on, on whatever port the OS gives: the
    router's READY line says which (see :func:`protocol.bus.bound_endpoint`)."""
    return f"{scheme}/{host}:0"


def zenoh_config(
    mode: str,
    listen: list[str] | tuple[str, ...] = (),
    connect: list[str] | tuple[str, ...] = (),
    lease_s: float = DEFAULT_LEASE_S,
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """A Zenoh config; ``config_file`` (JSON5, e.g. TLS or access control) is the base when given.

    The lease decides how soon a hung peer's liveliness token vanishes (about
    0.75 of it); runs take :func:`lease_for` the scenario's ``liveness_timeout_s``.
    """
    config = _from_file(Path(config_file)) if config_file else zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("transport/link/tx/lease", json.dumps(int(lease_s * 1000)))
    config.insert_json5("transport/link/tx/keep_alive", "4")
    # Zenoh's runtime threads (ZENOH_RUNTIME) are left at their defaults (an agent has 16 threads): a real
    # 256-camera plant with every runtime at one worker thread ran as the default did, 22 rounds, 23 messages
    # a camera, agents' PSS 41/38 MB (largest/median) against 42/38, and its wall time moved as the simulator's
    # beside it did (156 s / 46 s against 197 s / 59 s: the machine, not the threads; bench/simulate.py, 2 cores)
    # No shared memory: every process mapped the 16 MB pool of each other one (64 agents: 1 GB of RSS
    # apiece) and left its segment in /dev/shm when killed; messages here are small and TCP on loopback is ample.
    config.insert_json5("transport/shared_memory/enabled", "false")
    return config


TLS_FILES = ("root_ca_certificate", "listen_private_key", "listen_certificate", "connect_private_key",
             "connect_certificate")


def _from_file(path: Path) -> zenoh.Config:
    """A JSON5 Zenoh config whose relative TLS file names are relative to the file itself (Zenoh would
    take them relative to wherever the process runs), so that a directory of certificates made by
    ``vantage certs`` works wherever it is copied."""
    config = zenoh.Config.from_file(str(path))
    for name in TLS_FILES:
        value = json.loads(config.get_json(f"transport/link/tls/{name}"))
        if isinstance(value, str) and not Path(value).is_absolute():
            config.insert_json5(f"transport/link/tls/{name}", json.dumps(str(path.parent.resolve() / value)))
    return config


def client_config(connect: str, lease_s: float = DEFAULT_LEASE_S, config_file: str | Path | None = None) -> zenoh.Config:
    return zenoh_config("client", connect=[connect], lease_s=lease_s, config_file=config_file)


def exit_on_sigterm(code: int = 0) -> None:
    """Turn SIGTERM into SystemExit(code) so ``with zenoh.open(...)`` and ``finally`` blocks run.

    A process that exits with a callback subscriber or queryable still
    declared hangs (zenoh's callback threads are not daemons).
    """
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(code))


def wait_for_signal() -> None:
    """Block the main thread until a signal's handler ends the wait (SIGTERM through
    :func:`exit_on_sigterm`, SIGINT as KeyboardInterrupt).

    Not ``time.sleep``: the kernel hands a signal sent to the process to any of its threads (Zenoh's, the
    worker pool's); when another thread takes it, a main thread asleep in ``time.sleep`` is not woken and
    its Python handler waits for the sleep to end (a scene server outlived its SIGKILLed launcher so, in
    1 of ~90 chaos runs). The signal's wakeup fd wakes the main thread whichever thread took it.
    """
    read, write = os.pipe()
    os.set_blocking(write, False)
    previous = signal.set_wakeup_fd(write)
    try:
        while True:
            select.select([read], [], [])
            os.read(read, 512)  # the handler runs on the way back to Python
    finally:
        signal.set_wakeup_fd(previous)
        os.close(read)
        os.close(write)


class RouterWatch:
    """Notices that a client session has lost its router: no router connected for ``timeout_s``.

    Zenoh clients reconnect silently, so without this a process whose router died would wait forever.
    """

    CHECK_EVERY_S = 0.2

    def __init__(self, session: zenoh.Session, timeout_s: float):
        self.session, self.timeout_s = session, timeout_s
        self._last_seen: float | None = None
        self._last_check = -float("inf")

    def connected(self) -> bool:
        """Whether a router is connected right now."""
        return bool(self.session.info.routers_zid())

    def lost(self, now: float) -> bool:
        if now - self._last_check >= self.CHECK_EVERY_S:
            # time this process did not run (stopped, starved) is not time without a router: the
            # client reconnects as soon as it runs again, so the clock restarts then
            # (a gap in these checks longer than 10 of them: with the timeout as the measure, an agent
            # paused 17.9 s against an 18 s timeout gave up as soon as it ran again; chaos run 31)
            paused = now - self._last_check > 10 * self.CHECK_EVERY_S
            self._last_check = now
            if self.connected() or self._last_seen is None or paused:
                self._last_seen = now
        return now - self._last_seen > self.timeout_s


class ServiceError(Exception):
    """What a process needs from the bus or a service of the session is not there: it ends with exit 4
    and this one line."""


class Unreachable(ServiceError):
    """No session could be opened: the router is not there, or refused this process."""


def open_session(config: zenoh.Config, endpoint: str) -> zenoh.Session:
    """``zenoh.open``, with a refusal turned into :class:`Unreachable` naming the likely causes: Zenoh only
    says it could not connect, and the reason (a TLS alert) is in the router's log alone."""
    try:
        return zenoh.open(config)
    except zenoh.ZError:
        if endpoint.startswith("tls/"):
            causes = ("the router is not running there; this process's certificate is from another CA, expired "
                      "or missing (a client needs enable_mtls); the router's certificate does not name that "
                      "address (vantage certs --hosts); or the router is not a secure one")
        else:
            causes = "the router is not running there, or it is a secure one (tls/ only: give --secure DIR)"
        raise Unreachable(f"cannot join the router at {endpoint}: refused or unreachable. Likely: {causes}; "
                          "the router's log names the reason") from None
