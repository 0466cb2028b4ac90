"""Injected message faults (scenario ``faults:``): drop, duplicate and delay, at the sender.

A run's faults are reproducible whatever the machine's load. A negotiation message's fate is drawn
from a generator of its own, seeded by the scenario seed, the sender's index and what the message is
(receiver, type, round, and how many such messages the sender sent before): not from one stream that
the order of sends would shift. Messages that timing alone causes (PINGs and their ACKs, copies sent
again because a round was slow) draw from a stream of their own, so however many a loaded machine
sends, the negotiation messages meet the same faults. Delayed messages leave from one background
thread in due order; what is still waiting when the link closes is sent at once, so closing never
loses a message.
"""
from __future__ import annotations

import heapq
import logging
import os
import socket
import threading
import time
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

LAUNCHER_PID = "VANTAGE_LAUNCHER_PID"
"""Set by a launcher in every process it starts (launch/process.py): the faults it resumes (a pause) are
injected only where one is there to resume them."""
RELAY_CONTROL_ENV = "VANTAGE_RELAY_CONTROL"
"""Names, in an agent whose link a ``partition`` fault cuts, its relay's control port (launch/relay.py)."""


@dataclass(frozen=True)
class LinkFaults:
    drop_p: float = 0.0
    duplicate_p: float = 0.0
    delay_ms: tuple[float, float] = (0.0, 0.0)

    @property
    def any(self) -> bool:
        return self.drop_p > 0 or self.duplicate_p > 0 or self.delay_ms[1] > 0

    @classmethod
    def from_scenario(cls, faults: list) -> "LinkFaults":
        """The message faults of a scenario's ``faults:`` list (kill and restart faults are the launcher's)."""
        values: dict = {}
        for fault in faults:
            if fault.kind == "drop":
                values["drop_p"] = fault.p
            elif fault.kind == "duplicate":
                values["duplicate_p"] = fault.p
            elif fault.kind == "delay":
                values["delay_ms"] = tuple(sorted(fault.ms))
        return cls(**values)


def kill_round(faults: list, agent_id: str) -> int | None:
    """The round at whose start ``agent_id`` is to SIGKILL itself (a scenario ``kill`` fault given by
    round), or None. The launcher, watching the bus, came too late when rounds were quick: under load
    the victim had already finished."""
    return next((f.round for f in faults if f.kind == "kill" and f.agent == agent_id and f.round is not None), None)


def cut_round(faults: list, agent_id: str) -> tuple[int, float] | None:
    """(round, seconds): the round at whose start ``agent_id`` has its link cut, and for how long (a
    scenario ``partition`` fault given by round), or None. Asked for by the agent, as :func:`kill_round`."""
    return next(((f.round, f.seconds) for f in faults
                 if f.kind == "partition" and f.agent == agent_id and f.round is not None), None)


def pause_round(faults: list, agent_id: str) -> int | None:
    """The round at whose start ``agent_id`` stops itself (SIGSTOP; a scenario ``pause`` given by round;
    its launcher, seeing it stopped, sends SIGCONT ``seconds`` later), or None."""
    return next((f.round for f in faults if f.kind == "pause" and f.agent == agent_id and f.round is not None), None)


def cut_own_link(seconds: float) -> bool:
    """In an agent whose link a ``partition`` fault cuts: ask its relay to cut it for ``seconds`` and wait
    until it is cut; False (with a warning) if no launcher's relay is there to ask."""
    address = os.environ.get(RELAY_CONTROL_ENV)
    if not address:
        log.warning("fault: no relay to cut this agent's link (started without a launcher); not cut")
        return False
    host, port = address.rsplit(":", 1)
    try:
        with socket.create_connection((host, int(port)), timeout=5) as control:
            control.sendall(f"cut {seconds}\n".encode())
            return control.makefile().readline().strip() == "cut"
    except OSError as error:
        log.warning("fault: the relay at %s did not cut the link (%s)", address, error)
        return False


TIMED_STREAM = 1 << 20
"""The last seed word of the timing-driven messages' stream (a message's own seeds hold a round there)."""


class FaultyLink:
    """Wraps ``publish(key, payload)``: each message is dropped, duplicated and delayed as drawn from
    ``seed`` (a sequence of ints: the scenario seed, the sender's index, ...)."""

    def __init__(self, publish: Callable[[str, bytes], None], faults: LinkFaults, seed: tuple[int, ...]):
        self._publish, self.faults, self._seed = publish, faults, tuple(seed)
        self._timed = np.random.default_rng([*self._seed, TIMED_STREAM])
        self._timed_lock = threading.Lock()  # the PING responder and the agent's own thread both send
        self._sent: Counter[tuple] = Counter()
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._order = 0
        self._wake = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="delayed-sends", daemon=True)
        self._thread.start()

    def send(self, key: str, payload: bytes, identity: tuple[str, str, int] | None = None) -> None:
        """Send with faults: a negotiation message's drawn from its ``identity`` (receiver, type, round),
        a timing-driven one's (``identity`` None) from the timed stream."""
        if identity is None:
            with self._timed_lock:
                self._deliver(key, payload, self._timed, None)
            return
        receiver, kind, round_ = identity
        self._sent[identity] += 1
        words = [zlib.crc32(receiver.encode()), zlib.crc32(kind.encode()), round_, self._sent[identity]]
        self._deliver(key, payload, np.random.default_rng([*self._seed, *words]), identity)

    def _deliver(self, key: str, payload: bytes, rng: np.random.Generator, identity: tuple | None) -> None:
        copies = 0 if rng.random() < self.faults.drop_p else 1
        copies += int(copies and rng.random() < self.faults.duplicate_p)
        if copies == 0 and identity is not None:
            log.debug("fault: dropped %s to %s of round %d", identity[1], identity[0], identity[2])
        low, high = self.faults.delay_ms
        for _ in range(copies):
            due = time.monotonic() + float(rng.uniform(low, high)) / 1000.0
            with self._wake:
                heapq.heappush(self._queue, (due, self._order, key, payload))
                self._order += 1
                self._wake.notify()

    def _run(self) -> None:
        while True:
            with self._wake:
                while not self._closed and (not self._queue or self._queue[0][0] > time.monotonic()):
                    timeout = None if not self._queue else max(self._queue[0][0] - time.monotonic(), 0.0)
                    self._wake.wait(timeout)
                if self._closed:
                    return
                _, _, key, payload = heapq.heappop(self._queue)
            self._publish(key, payload)

    def close(self) -> None:
        with self._wake:
            self._closed = True
            waiting, self._queue = sorted(self._queue), []
            self._wake.notify()
        self._thread.join(timeout=5.0)
        for _, _, key, payload in waiting:
            self._publish(key, payload)
