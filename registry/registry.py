"""The Zenoh-backed registry: who is alive in a session, and what they are.

An agent holds a liveliness token at ``vantage/<session>/alive/<id>`` while it
lives and answers ``vantage/<session>/registry/<id>`` with its record. The
token vanishes within milliseconds when the process dies (its socket
closes), or after ~0.75 of the lease when it hangs.
"""
from __future__ import annotations

import queue
import socket
import threading
import time
from dataclasses import dataclass

import zenoh
from pydantic import BaseModel, ConfigDict, ValidationError

from protocol import keys


class AgentRecord(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str
    session: str
    pid: int
    host: str
    started: float
    """Unix time, seconds."""
    sensor: dict
    """Summary of the sensor model: optics, range of motion, body radius, candidates."""
    router: str | None = None
    """The Zenoh id of the router this agent is a client of (several routers: the one of its host)."""


def new_record(agent_id: str, session_id: str, pid: int, sensor: dict, router: str | None = None) -> AgentRecord:
    return AgentRecord(id=agent_id, session=session_id, pid=pid, host=socket.gethostname(), started=time.time(),
                       sensor=sensor, router=router)


class Registration:
    """Presence of one agent: its liveliness token and its record queryable, for a ``with`` block."""

    def __init__(self, session: zenoh.Session, record: AgentRecord):
        self.record = record
        self._payload = record.model_dump_json().encode()
        self._key = keys.record(record.session, record.id)
        self._queryable = session.declare_queryable(self._key, self._answer)
        self._token = session.liveliness().declare_token(keys.alive(record.session, record.id))

    def _answer(self, query: zenoh.Query) -> None:
        query.reply(self._key, self._payload)

    def close(self) -> None:
        self._token.undeclare()
        self._queryable.undeclare()

    def __enter__(self) -> "Registration":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def agent_of(key: str) -> str:
    return key.rsplit("/", 1)[-1]


def live_agents(session: zenoh.Session, session_id: str = "*", timeout_s: float = 2.0) -> set[tuple[str, str]]:
    """(session, agent id) of every agent whose liveliness token is there (``*``: of every session)."""
    live = set()
    for reply in session.liveliness().get(keys.alive(session_id), timeout=timeout_s):
        if reply.ok is not None:
            key = str(reply.ok.key_expr)
            live.add((keys.session_of(key), agent_of(key)))
    return live


def token_there(session: zenoh.Session, key: str, timeout_s: float = 1.0) -> bool:
    """Whether some liveliness token ``key`` (an agent's, the scene server's, a launcher's) is there."""
    return any(reply.ok is not None for reply in session.liveliness().get(key, timeout=timeout_s))


def answers(session: zenoh.Session, key: str, model: type[BaseModel], timeout_s: float = 2.0) -> list:
    """Every answer to a query of ``key`` that is a valid ``model`` (a foreign or broken one is skipped)."""
    valid = []
    for reply in session.get(key, timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            valid.append(model.model_validate_json(reply.ok.payload.to_bytes()))
        except ValidationError:
            continue
    return valid


def list_agents(session: zenoh.Session, session_id: str = "*", timeout_s: float = 2.0) -> list[AgentRecord]:
    """Records of the live agents of one session (``*``: all sessions), sorted by session and id."""
    live = live_agents(session, session_id, timeout_s)
    records = {(r.session, r.id): r for r in answers(session, keys.record(session_id), AgentRecord, timeout_s)
               if (r.session, r.id) in live}
    return [records[key] for key in sorted(records)]


@dataclass(frozen=True)
class PresenceEvent:
    agent_id: str
    joined: bool
    at: float
    """time.monotonic() when the event reached this process."""


class LaunchedWatcher:
    """The agents a launcher reports as living processes (their ``launched`` tokens), ready or not, and
    whether that launcher is there to say so; kept up to date on Zenoh's threads, read on the owner's."""

    def __init__(self, session: zenoh.Session, session_id: str):
        self._names: set[str] = set()
        self._launcher: bool | None = None
        """Whether the launcher's token is there (None: never seen: agents started by hand)."""
        self._lock = threading.Lock()
        liveliness = session.liveliness()
        self._subscribers = [
            liveliness.declare_subscriber(keys.launched(session_id), self._on_launched, history=True),
            liveliness.declare_subscriber(keys.launcher(session_id), self._on_launcher, history=True),
        ]

    def _on_launched(self, sample: zenoh.Sample) -> None:
        with self._lock:
            (self._names.add if sample.kind == zenoh.SampleKind.PUT else self._names.discard)(
                agent_of(str(sample.key_expr)))

    def _on_launcher(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._launcher = sample.kind == zenoh.SampleKind.PUT

    def names(self) -> set[str]:
        with self._lock:
            return set(self._names)

    def gone(self, agent_id: str) -> bool:
        """Whether ``agent_id``'s process is known not to live: no launcher ever reported on it, or the
        launcher, still there, no longer does. A launcher that is itself unheard of proves nothing (a
        router shutting down drops the launcher's tokens before the agents' own link)."""
        with self._lock:
            return agent_id not in self._names and self._launcher is not False

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()


class PresenceWatcher:
    """Join and leave events of a session's agents, queued for the owner's thread."""

    def __init__(self, session: zenoh.Session, session_id: str):
        self.events: queue.Queue[PresenceEvent] = queue.Queue()
        self._subscriber = session.liveliness().declare_subscriber(keys.alive(session_id), self._on_sample,
                                                                   history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        joined = sample.kind == zenoh.SampleKind.PUT
        self.events.put(PresenceEvent(agent_of(str(sample.key_expr)), joined, time.monotonic()))

    def close(self) -> None:
        self._subscriber.undeclare()
