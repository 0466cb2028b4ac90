"""Zenoh sessions for Vantage: explicit endpoints, no multicast scouting, lease from the scenario.

Every process of a run is a Zenoh client of one router (``vantage bus``); the
router is the only process that listens. Zenoh config values are JSON5 text.
"""
from __future__ import annotations

import json
import signal
import socket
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


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A TCP endpoint on a port the OS says is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        port = probe.getsockname()[1]
    return f"tcp/{host}:{port}"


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
    config = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    config.insert_json5("mode", json.dumps(mode))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("transport/link/tx/lease", json.dumps(int(lease_s * 1000)))
    config.insert_json5("transport/link/tx/keep_alive", "4")
    # No shared memory: every process mapped the 16 MB pool of each other one (64 agents: 1 GB of RSS
    # apiece) and left its segment in /dev/shm when killed; messages here are small and TCP on loopback is ample.
    config.insert_json5("transport/shared_memory/enabled", "false")
    return config


def client_config(connect: str, lease_s: float = DEFAULT_LEASE_S, config_file: str | Path | None = None) -> zenoh.Config:
    return zenoh_config("client", connect=[connect], lease_s=lease_s, config_file=config_file)


def exit_on_sigterm(code: int = 0) -> None:
    """Turn SIGTERM into SystemExit(code) so ``with zenoh.open(...)`` and ``finally`` blocks run.

    A process that exits with a callback subscriber or queryable still
    declared hangs (zenoh's callback threads are not daemons).
    """
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(code))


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
